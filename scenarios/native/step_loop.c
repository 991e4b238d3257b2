/*
 * step_loop.c -- the co-simulation master's macro steps over a fixed plan, in C (scenarios/steploop.py
 * compiles it with the system C compiler, as build_fmus.py compiles the FMUs' guard, and calls it through
 * ctypes with the GIL held).
 *
 * It does exactly what scenarios/master.py's Python loop does, in the same order and with the same
 * arithmetic (the results are the same to the last bit, tests/engine/master_test.py): for each macro step n
 * from grid[n], the signals' values (computed beforehand in Python) into their slots; then, group by group
 * (Gauss-Seidel between groups, Jacobi inside one), for every instance due at this step (n % k == 0): its
 * inputs gathered from the value slots and set in one call, then every due instance stepped by
 * grid[min(n + k, n_steps)] - grid[n], then every due instance's outputs got in one call and scattered into
 * their slots; and a row recorded every ``every`` steps and at the last one.  The first call whose status is
 * above Warning stops the loop: ``fail`` says at which step, instance and call (0 set, 1 step, 2 get), and
 * the rows recorded so far stay.
 */
#include <stdbool.h>
#include <stddef.h>

typedef int (*set2_t)(void *, const unsigned int *, size_t, const double *);
typedef int (*get2_t)(void *, const unsigned int *, size_t, double *);
typedef int (*step2_t)(void *, double, double, int);
typedef int (*set3_t)(void *, const unsigned int *, size_t, const double *, size_t);
typedef int (*get3_t)(void *, const unsigned int *, size_t, double *, size_t);
typedef int (*step3_t)(void *, double, double, bool, bool *, bool *, bool *, double *);

typedef struct {
    void *component;
    void *set, *get, *step;   /* fmi2SetReal, fmi2GetReal, fmi2DoStep or their FMI 3.0 Float64 versions */
    int fmi3;
    int k;                    /* stepped every k-th macro step */
    int n_in, n_out;
    const unsigned int *in_vr;
    const int *in_slot;
    double *in_val;
    const unsigned int *out_vr;
    const int *out_slot;
    double *out_val;
} HsInstance;

typedef struct {
    int n_groups;
    const int *group_start;   /* n_groups + 1 indices into ``inst`` */
    HsInstance *inst;
    int n_sig;
    const int *sig_slot;
    int n_rec;
    const int *rec_slot;
} HsPlan;

typedef struct {
    long step;
    int instance, call, status;
} HsFail;

static int set_inputs(HsInstance *x, const double *vals) {
    for (int j = 0; j < x->n_in; j++) x->in_val[j] = vals[x->in_slot[j]];
    if (x->fmi3) return ((set3_t)x->set)(x->component, x->in_vr, (size_t)x->n_in, x->in_val, (size_t)x->n_in);
    return ((set2_t)x->set)(x->component, x->in_vr, (size_t)x->n_in, x->in_val);
}

static int do_step(HsInstance *x, double t, double h) {
    if (x->fmi3) {
        bool event = false, stop = false, early = false;
        double last = 0.0;
        return ((step3_t)x->step)(x->component, t, h, true, &event, &stop, &early, &last);
    }
    return ((step2_t)x->step)(x->component, t, h, 1);
}

static int get_outputs(HsInstance *x, double *vals) {
    int s = x->fmi3 ? ((get3_t)x->get)(x->component, x->out_vr, (size_t)x->n_out, x->out_val, (size_t)x->n_out)
                    : ((get2_t)x->get)(x->component, x->out_vr, (size_t)x->n_out, x->out_val);
    if (s > 1) return s;
    for (int j = 0; j < x->n_out; j++) vals[x->out_slot[j]] = x->out_val[j];
    return s;
}

#define FAIL(i, c, s) do { fail->step = n; fail->instance = (i); fail->call = (c); fail->status = (s); return 1; } while (0)

/* Macro steps n0 .. n1-1 of a run of n_steps on ``grid`` (n_steps + 1 times).  ``sig``: the signals' values
   at each of these steps, n_sig per step.  ``rows``: the record (1 + n_rec columns), ``*row`` the next row
   to write.  0 when every step went through, 1 when a call failed (``fail``). */
int hs_macro_steps(const HsPlan *p, long n0, long n1, const double *grid, long n_steps, double *vals,
                   const double *sig, double *rows, long *row, long every, HsFail *fail) {
    const int width = 1 + p->n_rec;
    for (long n = n0; n < n1; n++) {
        const double t = grid[n];
        const double *sn = sig + (n - n0) * p->n_sig;
        for (int s = 0; s < p->n_sig; s++) vals[p->sig_slot[s]] = sn[s];
        for (int g = 0; g < p->n_groups; g++) {
            const int a = p->group_start[g], b = p->group_start[g + 1];
            for (int i = a; i < b; i++) {
                HsInstance *x = &p->inst[i];
                if (n % x->k != 0 || x->n_in == 0) continue;
                int s = set_inputs(x, vals);
                if (s > 1) FAIL(i, 0, s);
            }
            for (int i = a; i < b; i++) {
                HsInstance *x = &p->inst[i];
                if (n % x->k != 0) continue;
                const long m = n + x->k < n_steps ? n + x->k : n_steps;
                int s = do_step(x, t, grid[m] - t);
                if (s > 1) FAIL(i, 1, s);
            }
            for (int i = a; i < b; i++) {
                HsInstance *x = &p->inst[i];
                if (n % x->k != 0 || x->n_out == 0) continue;
                int s = get_outputs(x, vals);
                if (s > 1) FAIL(i, 2, s);
            }
        }
        if ((n + 1) % every == 0 || n + 1 == n_steps) {
            double *r = rows + (*row) * width;
            r[0] = grid[n + 1];
            for (int c = 0; c < p->n_rec; c++) r[1 + c] = vals[p->rec_slot[c]];
            (*row)++;
        }
    }
    return 0;
}
