/*
 * kernels.c -- compiled forms of physics steps that dominate a co-simulation's time, for the FMUs.
 *
 * Each kernel is a transcription of a plain Python form in components/, which stays the reference: the same
 * operations in the same order, so that the results are the same to the last bit (IEEE double arithmetic,
 * the C library's pow/tanh/sqrt as Python's, no contraction into fused multiply-adds: -ffp-contract=off).
 * tests/physics/kernels_test.py compares them bit for bit over random states and ports.  build_fmus.py
 * compiles this file into each FMU's package (kernels.so); the adapters use a kernel when it is there and
 * fall back to the Python form when it is not (no compiler, not Linux) or when it declines a step.
 *
 * hs_gear_motor_step -- components/gear_motor.py, GearMotor.step (RK4 sub-steps under the stiffness bound of
 * stiffness_estimate) and the pressure rates at the step's end that the adapter publishes.
 * hs_servovalve_step -- components/servovalve.py, the spool's exact step and the work ports' two forms.
 * hs_pressure_valve_step -- components/pressure_valve.py, the spool's exact step and the metering edges.
 */
#include <math.h>
#include <string.h>

/* the motor's constants, as GearMotor.__init__ binds them (components/adapters/kernels.py packs them) */
enum { M_DM, M_KP, M_KC, M_JM, M_B0, M_B1, M_B2, M_TC, M_WS, M_C0, M_C1, M_N, M_PR, M_HMAX, M_RK4_LIMIT,
       M_MAX_SUBSTEPS, M_COUNT };
/* one port (components/interfaces.py, FlowPort, without tau_lin: both ports share the step's offset) */
enum { P_Q, P_DQ_DP, P_P_LIN, P_DQ_DT, P_K_S, P_DKS_DT, P_P_S, P_K_T, P_DKT_DT, P_P_T, P_P_TR, P_ORIFICE, P_COUNT };
/* the step's inputs: step size, the ports' tau_lin, the state, port A, port B, the load port */
enum { I_H = 0, I_TAU = 1, I_X = 2, I_A = 6, I_B = I_A + P_COUNT, I_LOAD = I_B + P_COUNT, I_COUNT = I_LOAD + 4 };
/* the outputs: the new state, dp_A/dt and dp_B/dt at its end, the sub-steps taken */
enum { O_X = 0, O_DPA = 4, O_DPB = 5, O_N = 6, O_COUNT = 7 };

typedef struct {
    /* motor */
    double dm, kc, jt, b0, b1, b2, tc, ws, c0, c1, pr2, e, bl, t0;
    /* per port: linear form q0 + qs p + qt tau, or orifice edges k0 + rate tau */
    int orifice[2];
    double q0[2], qs[2], qt[2];
    double s0[2], sr[2], t0e[2], tr[2], ps[2], pt[2], r2[2];
} Motor;

/* Python's max(a, b): the first unless the second is larger */
static double py_max(double a, double b) { return b > a ? b : a; }

/* one port's flow at receiving pressure p, tau into the step (GearMotor.derivative_function: supply / the
   inlined orifice form, the same terms in the same order) */
static double flow(const Motor *m, int k, double p, double tau) {
    if (!m->orifice[k]) return m->q0[k] + m->qs[k] * p + m->qt[k] * tau;
    double out = 0.0, c, d;
    c = m->s0[k] + m->sr[k] * tau;
    if (c > 0.0) {
        d = m->ps[k] - p;
        out += c * d * pow(d * d + m->r2[k], -0.25);
    }
    c = m->t0e[k] + m->tr[k] * tau;
    if (c > 0.0) {
        d = p - m->pt[k];
        out -= c * d * pow(d * d + m->r2[k], -0.25);
    }
    return out;
}

/* f(omega, p_A, p_B, tau) -> (omega', p_A', p_B') of GearMotor.derivative_function */
static void rhs(const Motor *m, double w, double pa, double pb, double tau, double *dw, double *dpa, double *dpb) {
    double aw = fabs(w);
    double p = pa - pb;
    double friction = w * (m->b0 + m->b1 * aw + m->b2 * w * w) + (m->tc != 0.0 ? m->tc * tanh(w / m->ws) : 0.0);
    double leak = (m->c0 + m->c1 * aw) * p * pow(p * p + m->pr2, m->e);
    *dw = (m->dm * p - friction - m->t0 - m->bl * w) / m->jt;
    double displaced = m->dm * w + leak;
    *dpa = m->kc * (flow(m, 0, pa, tau) - displaced);
    *dpb = m->kc * (flow(m, 1, pb, tau) + displaced);
}

/* GearMotor._port_slope */
static double port_slope(const double *q) {
    double slope = fabs(q[P_DQ_DP]);
    if (q[P_ORIFICE] != 0.0) {
        double k_open = py_max(fabs(q[P_K_S]), fabs(q[P_K_T]));
        slope = py_max(slope, k_open / sqrt(q[P_P_TR]));
    }
    return slope;
}

/* Advance the motor by in[I_H] (layout above); 0 and the outputs in ``out``, or -1: the Python form must
   take this step (more sub-steps than allowed: it raises with its message). */
int hs_gear_motor_step(const double *c, const double *in, double *out) {
    const double *qa = in + I_A, *qb = in + I_B, *load = in + I_LOAD;
    double h = in[I_H], tau_lin = in[I_TAU];
    double w = in[I_X], pa = in[I_X + 1], pb = in[I_X + 2], th = in[I_X + 3];
    Motor m;
    m.dm = c[M_DM]; m.kc = c[M_KC]; m.jt = c[M_JM] + load[2];
    m.b0 = c[M_B0]; m.b1 = c[M_B1]; m.b2 = c[M_B2]; m.tc = c[M_TC]; m.ws = c[M_WS];
    m.c0 = c[M_C0]; m.c1 = c[M_C1]; m.pr2 = c[M_PR] * c[M_PR]; m.e = 0.5 * (c[M_N] - 1.0);
    m.bl = load[1];
    m.t0 = load[0] - m.bl * load[3];
    const double *ports[2] = {qa, qb};
    for (int k = 0; k < 2; k++) {
        const double *q = ports[k];
        m.orifice[k] = q[P_ORIFICE] != 0.0;
        m.qs[k] = q[P_DQ_DP];
        m.qt[k] = q[P_DQ_DT];
        m.q0[k] = q[P_Q] - m.qs[k] * q[P_P_LIN] - m.qt[k] * tau_lin;
        m.s0[k] = q[P_K_S] - q[P_DKS_DT] * tau_lin;
        m.sr[k] = q[P_DKS_DT];
        m.t0e[k] = q[P_K_T] - q[P_DKT_DT] * tau_lin;
        m.tr[k] = q[P_DKT_DT];
        m.ps[k] = q[P_P_S];
        m.pt[k] = q[P_P_T];
        m.r2[k] = q[P_P_TR] * q[P_P_TR];
    }
    /* GearMotor.stiffness_estimate */
    double p = pa - pb, n = c[M_N], pr = c[M_PR];
    double s = p * p + pr * pr;
    double dg = pow(s, 0.5 * (n - 3.0)) * (n * p * p + pr * pr);
    double dleak = (m.c0 + m.c1 * fabs(w)) * dg;
    double j = c[M_JM] + load[2];
    double slope = py_max(port_slope(qa), port_slope(qb));
    double pressure_pole = m.kc * (slope + 2.0 * dleak);
    double thw = tanh(w / m.ws);
    double fslope = m.b0 + 2.0 * m.b1 * fabs(w) + 3.0 * m.b2 * w * w + m.tc * (1.0 - thw * thw) / m.ws;
    double speed_pole = fabs(fslope + load[1]) / j;
    double hydraulic_mode = sqrt(c[M_KP] * m.dm * m.dm / j);
    double lam = pressure_pole + speed_pole + hydraulic_mode;
    /* GearMotor.step: h_lim, then integrators.substeps */
    double h_max = c[M_HMAX];
    double r = lam > 0.0 ? c[M_RK4_LIMIT] / lam : 0.0;
    double h_lim = lam > 0.0 ? (r < h_max ? r : h_max) : h_max;     /* Python's min(h_max, r) */
    double ratio = h_lim > 0.0 ? h / h_lim : INFINITY;
    if (!(ratio <= c[M_MAX_SUBSTEPS])) return -1;
    double nc = ceil(ratio - 1e-9);
    long ns = nc > 1.0 ? (long)nc : 1;
    double dt = h / (double)ns;
    double half = 0.5 * dt;
    double a1, b1, c1, a2, b2, c2, a3, b3, c3, a4, b4, c4;
    for (long i = 0; i < ns; i++) {
        double tau = (double)i * dt;
        rhs(&m, w, pa, pb, tau, &a1, &b1, &c1);
        rhs(&m, w + half * a1, pa + half * b1, pb + half * c1, tau + half, &a2, &b2, &c2);
        rhs(&m, w + half * a2, pa + half * b2, pb + half * c2, tau + half, &a3, &b3, &c3);
        rhs(&m, w + dt * a3, pa + dt * b3, pb + dt * c3, tau + dt, &a4, &b4, &c4);
        th += dt / 6.0 * (w + 2.0 * (w + half * a1) + 2.0 * (w + half * a2) + (w + dt * a3));
        w += dt / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4);
        pa += dt / 6.0 * (b1 + 2.0 * b2 + 2.0 * b3 + b4);
        pb += dt / 6.0 * (c1 + 2.0 * c2 + 2.0 * c3 + c4);
    }
    out[O_X] = w; out[O_X + 1] = pa; out[O_X + 2] = pb; out[O_X + 3] = th;
    double dw;
    rhs(&m, w, pa, pb, h, &dw, &out[O_DPA], &out[O_DPB]);   /* GearMotor adapter's _publish: f at tau = h */
    out[O_N] = (double)ns;
    return 0;
}

/*
 * hs_servovalve_step -- components/servovalve.py, Servovalve.spool_step then Servovalve.ports at the new spool,
 * as the adapter publishes them (components/adapters/Servovalve.py, _publish).
 */
/* the valve's constants (Servovalve.__init__) and the step's inputs */
enum { V_TAU, V_KVC, V_C, V_PS, V_PT, V_PTR_EDGE, V_SQRT2, V_COUNT };
enum { VI_SPOOL, VI_U, VI_DU_DT, VI_H, VI_PA, VI_PB, VI_COUNT };
/* the outputs, in ServovalveKernel.NAMES order (components/adapters/kernels.py) */
enum { VO_SPOOL, VO_XV, VO_QA, VO_QB, VO_SA, VO_SB, VO_PA_LIN, VO_PB_LIN, VO_DQA_DT, VO_DQB_DT, VO_QL,
       VO_KSA, VO_DKSA, VO_KTA, VO_DKTA, VO_PS, VO_PT, VO_PTR, VO_ORIFICE, VO_KSB, VO_DKSB, VO_KTB, VO_DKTB,
       VO_COUNT };

/* hydraulics.orifice_flow with coefficient 1.0 */
static void orifice_unit(double dp, double ptr, double *q, double *dq) {
    double s = dp * dp + ptr * ptr;
    double r = pow(s, -0.25);
    *q = 1.0 * dp * r;
    *dq = 1.0 * (0.5 * dp * dp + ptr * ptr) * r / s;
}

int hs_servovalve_step(const double *c, const double *in, double *out) {
    double tau = c[V_TAU], kvc = c[V_KVC], ps = c[V_PS], pt = c[V_PT], ptr = c[V_PTR_EDGE];
    double x_v = in[VI_SPOOL], u = in[VI_U], du_dt = in[VI_DU_DT], h = in[VI_H], p_a = in[VI_PA], p_b = in[VI_PB];
    /* spool_step */
    double a = exp(-h / tau);
    x_v = a * x_v + (1.0 - a) * kvc * u + kvc * du_dt * (h - tau * (1.0 - a));
    /* ports */
    double rate = (kvc * u - x_v) / tau;
    double ke = c[V_SQRT2] * c[V_C];
    double k = ke * x_v, dk = ke * rate;
    double ga, dga, gb, dgb, qa, sa, qb, sb;
    if (x_v >= 0.0) {
        orifice_unit(ps - p_a, ptr, &ga, &dga);       /* supply -> A */
        orifice_unit(p_b - pt, ptr, &gb, &dgb);       /* B -> tank */
        qa = k * ga; sa = -k * dga; qb = -k * gb; sb = -k * dgb;
    } else {
        orifice_unit(p_a - pt, ptr, &ga, &dga);       /* A -> tank */
        orifice_unit(ps - p_b, ptr, &gb, &dgb);       /* supply -> B */
        qa = k * ga; sa = k * dga; qb = -k * gb; sb = k * dgb;
    }
    out[VO_SPOOL] = x_v; out[VO_XV] = x_v;
    out[VO_QA] = qa; out[VO_QB] = qb; out[VO_SA] = sa; out[VO_SB] = sb;
    out[VO_PA_LIN] = p_a; out[VO_PB_LIN] = p_b;
    out[VO_DQA_DT] = ke * ga * rate; out[VO_DQB_DT] = -ke * gb * rate;
    out[VO_QL] = 0.5 * (qa - qb);
    out[VO_KSA] = k; out[VO_DKSA] = dk; out[VO_KTA] = -k; out[VO_DKTA] = -dk;
    out[VO_PS] = ps; out[VO_PT] = pt; out[VO_PTR] = ptr; out[VO_ORIFICE] = 1.0;
    out[VO_KSB] = -k; out[VO_DKSB] = -dk; out[VO_KTB] = k; out[VO_DKTB] = dk;
    return 0;
}

/*
 * hs_pressure_valve_step -- components/pressure_valve.py, ProportionalPressureValve.spool_step (its exact
 * discretisation for the step, computed and kept by the Python form, passed in), then flows and ports at the
 * new spool as the adapter publishes them (components/adapters/ProportionalValve.py, _publish).
 */
enum { W_KF, W_AR, W_K, W_U, W_PS, W_PT, W_PTR, W_COUNT };
/* inputs: the discretisation (Phi 2x2 by rows, Gamma0, Gamma1), the spool, the command, the pressures, the rates */
enum { WI_P11, WI_P12, WI_P21, WI_P22, WI_G1, WI_G2, WI_R1, WI_R2, WI_XS, WI_VS, WI_VI, WI_PA, WI_PB, WI_DPA, WI_DPB,
       WI_DVI, WI_COUNT };
/* outputs, in PressureValveKernel.NAMES order (components/adapters/kernels.py) */
enum { WO_XS, WO_VS, WO_QA, WO_QB, WO_SA, WO_SB, WO_PA_LIN, WO_PB_LIN, WO_DQA_DT, WO_DQB_DT, WO_QL, WO_KSA, WO_DKSA,
       WO_KTA, WO_DKTA, WO_PS, WO_PT, WO_PTR, WO_ORIFICE, WO_KSB, WO_DKSB, WO_KTB, WO_DKTB, WO_COUNT };

/* hydraulics.orifice_flow */
static void orifice(double coefficient, double dp, double ptr, double *q, double *dq) {
    double s = dp * dp + ptr * ptr;
    double r = pow(s, -0.25);
    *q = coefficient * dp * r;
    *dq = coefficient * (0.5 * dp * dp + ptr * ptr) * r / s;
}

int hs_pressure_valve_step(const double *c, const double *in, double *out) {
    double k = c[W_K], u = c[W_U], ps = c[W_PS], pt = c[W_PT], ptr = c[W_PTR];
    double p_a = in[WI_PA], p_b = in[WI_PB];
    /* spool_step */
    double f = c[W_KF] * in[WI_VI] - c[W_AR] * (p_a - p_b);
    double df = c[W_KF] * in[WI_DVI] - c[W_AR] * (in[WI_DPA] - in[WI_DPB]);
    double x0 = in[WI_XS], v0 = in[WI_VS];
    double x_s = in[WI_P11] * x0 + in[WI_P12] * v0 + in[WI_G1] * f + in[WI_R1] * df;
    double v_s = in[WI_P21] * x0 + in[WI_P22] * v0 + in[WI_G2] * f + in[WI_R2] * df;
    /* flows */
    double open_plus = u + x_s, open_minus = u - x_s;
    double kp = open_plus > 0.0 ? k * open_plus : 0.0;
    double km = open_minus > 0.0 ? k * open_minus : 0.0;
    double q1, d1, q2, d2, q3, d3, q4, d4;
    orifice(kp, ps - p_a, ptr, &q1, &d1);
    orifice(km, p_a - pt, ptr, &q4, &d4);
    orifice(km, ps - p_b, ptr, &q2, &d2);
    orifice(kp, p_b - pt, ptr, &q3, &d3);
    double g1 = open_plus > 0.0 ? q1 / open_plus : 0.0;
    double g3 = open_plus > 0.0 ? q3 / open_plus : 0.0;
    double g4 = open_minus > 0.0 ? q4 / open_minus : 0.0;
    double g2 = open_minus > 0.0 ? q2 / open_minus : 0.0;
    double q_a = q1 - q4, q_b = q2 - q3;
    double dq_a_dx = g1 + g4, dq_b_dx = -g2 - g3;
    /* _publish and ports */
    out[WO_XS] = x_s; out[WO_VS] = v_s;
    out[WO_QA] = q_a; out[WO_QB] = q_b;
    out[WO_SA] = -d1 - d4; out[WO_SB] = -d2 - d3;
    out[WO_PA_LIN] = p_a; out[WO_PB_LIN] = p_b;
    out[WO_DQA_DT] = dq_a_dx * v_s; out[WO_DQB_DT] = dq_b_dx * v_s;
    out[WO_QL] = 0.5 * (q_a - q_b);
    double plus = k * (u + x_s), minus = k * (u - x_s), rate = k * v_s;
    out[WO_KSA] = plus; out[WO_DKSA] = rate; out[WO_KTA] = minus; out[WO_DKTA] = -rate;
    out[WO_PS] = ps; out[WO_PT] = pt; out[WO_PTR] = ptr; out[WO_ORIFICE] = 1.0;
    out[WO_KSB] = minus; out[WO_DKSB] = -rate; out[WO_KTB] = plus; out[WO_DKTB] = rate;
    return 0;
}

/*
 * hs_expm6 -- the exponential of a 6x6 matrix (row-major) by scaling and squaring with a diagonal Pade
 * approximant, degree and scaling chosen as in Al-Mohy & Higham, "A new scaling and squaring algorithm for
 * the matrix exponential", SIAM J. Matrix Anal. Appl. 31 (2009), Algorithm 3.1 (the algorithm behind
 * scipy.linalg.expm, which the cylinder's Python form calls): norms of powers of A instead of the norm of A,
 * so that a badly scaled matrix (the cylinder's Jacobian mixes Pa, m and m/s) is not over-scaled. Exact
 * 1-norms (the matrix is small). Returns 0, or -1 if the linear solve meets a zero pivot or a value is not
 * finite: the caller then takes the Python form. This is the one kernel that does not give the Python form's
 * floats to the bit (its rounding is its own, not LAPACK's); tests/physics/kernels_test.py bounds the
 * difference against scipy.linalg.expm.
 */
#define EN 6
typedef double Mat[EN * EN];

/* C = A B, each element's products summed in k's order from 0.0 (a row at a time, so the compiler can keep the
   row in registers: the same floats as the inner-product loop) */
static void mat_mul(const double *a, const double *b, double *c) {
    for (int i = 0; i < EN; i++) {
        double row[EN] = {0.0, 0.0, 0.0, 0.0, 0.0, 0.0};
        for (int k = 0; k < EN; k++) {
            double aik = a[i * EN + k];
            for (int j = 0; j < EN; j++) row[j] += aik * b[k * EN + j];
        }
        for (int j = 0; j < EN; j++) c[i * EN + j] = row[j];
    }
}

static double norm1(const double *a) {          /* largest column sum of |a| */
    double best = 0.0;
    for (int j = 0; j < EN; j++) {
        double s = 0.0;
        for (int i = 0; i < EN; i++) s += fabs(a[i * EN + j]);
        if (!(s <= best)) best = s;             /* a NaN is kept: the caller declines */
    }
    return best;
}

/* || |A|^p ||_1 for the truncation-error bound of the degree-m approximant (p = 2m + 1), exact: the row of
   column sums of |A|^p, built by p products of a row vector with |A| */
static double abs_power_norm(const double *abs_a, int p, double scale) {
    double v[EN], w[EN];
    for (int j = 0; j < EN; j++) v[j] = 1.0;
    for (int k = 0; k < p; k++) {
        for (int j = 0; j < EN; j++) {
            double s = 0.0;
            if (scale == 1.0)       /* x * 1.0 is x: the same sums without the multiplications (0.89 of a step) */
                for (int i = 0; i < EN; i++) s += v[i] * abs_a[i * EN + j];
            else
                for (int i = 0; i < EN; i++) s += v[i] * abs_a[i * EN + j] * scale;
            w[j] = s;
        }
        for (int j = 0; j < EN; j++) v[j] = w[j];
    }
    double best = 0.0;
    for (int j = 0; j < EN; j++) if (!(v[j] <= best)) best = v[j];
    return best;
}

/* the extra scaling the truncation error of degree m asks for (Al-Mohy & Higham's ell), with A scaled by
   `scale`; u_over_c = unit roundoff / |c_(2m+1)| */
static int ell(const double *abs_a, double norm_a, int m, double scale, double u_over_c) {
    if (norm_a <= 0.0) return 0;
    if (scale == 1.0) {
        /* || |A|^(2m+1) ||_1 <= || |A|^2 ||_1^m ||A||_1 (the 1-norm is submultiplicative): when that bound is at
           most half the tolerance, the norm computed below is under the tolerance too (its rounding is of order
           1e-14) and ell is 0 -- the same answer without its 2m+1 products (the cylinder's balanced matrices:
           a bound of about 1.4e4 against 6.6e5 at degree 9) */
        double b2 = abs_power_norm(abs_a, 2, 1.0);
        double bound = b2;
        for (int k = 1; k < m; k++) bound *= b2;        /* b2^m by products: pow's cost for an integer power */
        if (bound <= 0.5 * u_over_c) return 0;
    }
    double alpha = abs_power_norm(abs_a, 2 * m + 1, scale) / (norm_a * scale);
    double l = ceil(log2(alpha / u_over_c) / (2.0 * m));
    if (!(l < 1000.0)) return 2000;             /* not finite: more scaling than hs_expm6 accepts */
    return l > 0.0 ? (int)l : 0;
}

static const double PADE3[] = {120.0, 60.0, 12.0, 1.0};
static const double PADE5[] = {30240.0, 15120.0, 3360.0, 420.0, 30.0, 1.0};
static const double PADE7[] = {17297280.0, 8648640.0, 1995840.0, 277200.0, 25200.0, 1512.0, 56.0, 1.0};
static const double PADE9[] = {17643225600.0, 8821612800.0, 2075673600.0, 302702400.0, 30270240.0, 2162160.0,
                               110880.0, 3960.0, 90.0, 1.0};
static const double PADE13[] = {64764752532480000.0, 32382376266240000.0, 7771770303897600.0,
                                1187353796428800.0, 129060195264000.0, 10559470521600.0, 670442572800.0,
                                33522128640.0, 1323241920.0, 40840800.0, 960960.0, 16380.0, 182.0, 1.0};

/* solve (V - U) X = (V + U)[:, c0 .. c0 + nc - 1] by Gaussian elimination with partial pivoting; X (EN rows of
   nc) into `x`.  The pivots depend on V - U only and each column is eliminated and substituted by itself, so a
   column comes out the same whether it is solved alone (nc = 1) or with the others (nc = EN) */
static int pade_solve(const double *u, const double *v, int c0, int nc, double *x) {
    Mat q;
    for (int i = 0; i < EN * EN; i++) q[i] = v[i] - u[i];
    for (int i = 0; i < EN; i++)
        for (int k = 0; k < nc; k++) x[i * nc + k] = v[i * EN + c0 + k] + u[i * EN + c0 + k];
    for (int col = 0; col < EN; col++) {
        int piv = col;
        for (int r = col + 1; r < EN; r++) if (fabs(q[r * EN + col]) > fabs(q[piv * EN + col])) piv = r;
        if (!(q[piv * EN + col] != 0.0)) return -1;
        if (piv != col) {
            for (int k = 0; k < EN; k++) { double t = q[col * EN + k]; q[col * EN + k] = q[piv * EN + k]; q[piv * EN + k] = t; }
            for (int k = 0; k < nc; k++) { double t = x[col * nc + k]; x[col * nc + k] = x[piv * nc + k]; x[piv * nc + k] = t; }
        }
        for (int r = col + 1; r < EN; r++) {
            double f = q[r * EN + col] / q[col * EN + col];
            if (f == 0.0) continue;
            for (int k = col; k < EN; k++) q[r * EN + k] -= f * q[col * EN + k];
            for (int k = 0; k < nc; k++) x[r * nc + k] -= f * x[col * nc + k];
        }
    }
    for (int r = EN - 1; r >= 0; r--)
        for (int k = 0; k < nc; k++) {
            double s = x[r * nc + k];
            for (int j = r + 1; j < EN; j++) s -= q[r * EN + j] * x[j * nc + k];
            x[r * nc + k] = s / q[r * EN + r];
        }
    return 0;
}

/* exp(A) into ``out`` (6x6, a Mat), or with ``col_index`` >= 0 only its column col_index into out[0..5]: without
   squarings only that column is solved for and checked for finite values (another column's overflow, entries
   near 1e306 that no cylinder makes, does not decline it); with squarings the whole matrix is made first */
static int expm6_core(const double *a_in, double *out, int col_index) {
    Mat a, a2, a4, a6, a8, abs_a, u, v, t, t2;
    const double theta3 = 1.495585217958292e-2, theta5 = 2.539398330063230e-1, theta7 = 9.504178996162932e-1,
                 theta9 = 2.097847961257068e0, theta13 = 4.25;
    /* unit roundoff 2^-53 over |c_(2m+1)|, the leading coefficient of the degree-m approximant's error */
    const double uc3 = 1.1191048088221578e-11, uc5 = 1.1167770708198077e-06, uc7 = 4.9826124310493469e-01,
                 uc9 = 6.5662862500000000e+05, uc13 = 1.2573361865339437e+19;
    for (int i = 0; i < EN * EN; i++) { a[i] = a_in[i]; abs_a[i] = fabs(a_in[i]); }
    double norm_a = norm1(a);
    if (!isfinite(norm_a)) return -1;           /* an entry not finite */
    mat_mul(a, a, a2);
    mat_mul(a2, a2, a4);
    mat_mul(a4, a2, a6);
    /* ||A^4||^(1/4) and ||A^6||^(1/6) by roots (sqrt is correctly rounded; pow costs several times more): within
       an ulp or two of pow's.  They only pick the degree: a norm within an ulp or two of a threshold may get the
       neighbouring degree, which is as accurate there (none of the cylinder's matrices has been seen there) */
    double d4 = sqrt(sqrt(norm1(a4))), d6 = cbrt(sqrt(norm1(a6)));
    double eta1 = d4 > d6 ? d4 : d6;
    int m = 13, s = 0;
    const double *b = PADE13;
    if (eta1 < theta3 && ell(abs_a, norm_a, 3, 1.0, uc3) == 0) { m = 3; b = PADE3; }
    else if (eta1 < theta5 && ell(abs_a, norm_a, 5, 1.0, uc5) == 0) { m = 5; b = PADE5; }
    else {
        mat_mul(a4, a4, a8);
        double d8 = sqrt(sqrt(sqrt(norm1(a8))));
        double eta3 = d6 > d8 ? d6 : d8;
        if (eta3 < theta7 && ell(abs_a, norm_a, 7, 1.0, uc7) == 0) { m = 7; b = PADE7; }
        else if (eta3 < theta9 && ell(abs_a, norm_a, 9, 1.0, uc9) == 0) { m = 9; b = PADE9; }
        else {
            mat_mul(a4, a6, t);
            double d10 = pow(norm1(t), 0.1);
            double eta4 = d8 > d10 ? d8 : d10;
            double eta5 = eta3 < eta4 ? eta3 : eta4;
            double sc = eta5 > 0.0 ? ceil(log2(eta5 / theta13)) : 0.0;
            if (!(sc <= 1000.0)) return -1;     /* the powers overflowed (or a NaN): the Python form decides */
            s = sc > 0.0 ? (int)sc : 0;
            s += ell(abs_a, norm_a, 13, ldexp(1.0, -s), uc13);
            if (s > 1000) return -1;
        }
    }
    if (m == 13) {
        double s1 = ldexp(1.0, -s), s2 = ldexp(1.0, -2 * s), s4 = ldexp(1.0, -4 * s), s6 = ldexp(1.0, -6 * s);
        for (int i = 0; i < EN * EN; i++) { a[i] *= s1; a2[i] *= s2; a4[i] *= s4; a6[i] *= s6; }
        /* U = A [A6 (b13 A6 + b11 A4 + b9 A2) + b7 A6 + b5 A4 + b3 A2 + b1 I],
           V = A6 (b12 A6 + b10 A4 + b8 A2) + b6 A6 + b4 A4 + b2 A2 + b0 I */
        for (int i = 0; i < EN * EN; i++) t[i] = b[13] * a6[i] + b[11] * a4[i] + b[9] * a2[i];
        mat_mul(a6, t, t2);
        for (int i = 0; i < EN * EN; i++) t2[i] += b[7] * a6[i] + b[5] * a4[i] + b[3] * a2[i];
        for (int i = 0; i < EN; i++) t2[i * EN + i] += b[1];
        mat_mul(a, t2, u);
        for (int i = 0; i < EN * EN; i++) t[i] = b[12] * a6[i] + b[10] * a4[i] + b[8] * a2[i];
        mat_mul(a6, t, v);
        for (int i = 0; i < EN * EN; i++) v[i] += b[6] * a6[i] + b[4] * a4[i] + b[2] * a2[i];
        for (int i = 0; i < EN; i++) v[i * EN + i] += b[0];
    } else {
        /* U = A sum_k b_(2k+1) A^(2k), V = sum_k b_(2k) A^(2k), with the even powers at hand */
        const double *even[5] = {a, a2, a4, a6, a8};     /* even[0] unused */
        for (int i = 0; i < EN * EN; i++) { t[i] = 0.0; v[i] = 0.0; }
        for (int i = 0; i < EN; i++) { t[i * EN + i] = b[1]; v[i * EN + i] = b[0]; }
        for (int k = 1; 2 * k <= m - 1; k++)
            for (int i = 0; i < EN * EN; i++) { t[i] += b[2 * k + 1] * even[k][i]; v[i] += b[2 * k] * even[k][i]; }
        mat_mul(a, t, u);
    }
    if (col_index >= 0 && s == 0) {
        if (pade_solve(u, v, col_index, 1, out) != 0) return -1;
        for (int i = 0; i < EN; i++) if (!isfinite(out[i])) return -1;
        return 0;
    }
    if (pade_solve(u, v, 0, EN, out) != 0) return -1;
    for (int k = 0; k < s; k++) {
        mat_mul(out, out, t);
        for (int i = 0; i < EN * EN; i++) out[i] = t[i];
    }
    for (int i = 0; i < EN * EN; i++) if (!isfinite(out[i])) return -1;
    if (col_index >= 0)
        for (int i = 0; i < EN; i++) out[i] = out[i * EN + col_index];  /* reads only entries not yet written */
    return 0;
}

int hs_expm6(const double *a_in, double *out) {
    return expm6_core(a_in, out, -1);
}

/* The last column of exp(A) through a balanced matrix: B = D^-1 A D with D a diagonal of powers of two
   (Parlett and Reinsch's balancing, radix 2, as LAPACK's dgebal without permutations), exp(A) = D exp(B) D^-1.
   Scaling by powers of two is exact, so B is A's similarity transform without rounding; what changes is the
   exponential's work and error.  The cylinder's augmented matrix mixes pressures (1e6 Pa) with positions
   (1e-3 m): its 1-norm is about 8e6 at a 0.1 ms step, which asks for about 21 squarings, each adding rounding;
   balanced it is about 2 (no squaring), the step's cost falls to a fraction and the last column is correct
   to a few units in the last place against 50 digits (scipy's unbalanced expm: 1e-11 to 2e-10 relative).
   ``col``: exp(A)[:, 5]; -1 if the exponential fails (not finite, more scaling than hs_expm6 accepts). */
static int expm6_last_column_balanced(const double *a_in, double *col) {
    Mat b, e;
    double d[EN];
    for (int i = 0; i < EN * EN; i++) b[i] = a_in[i];
    for (int i = 0; i < EN; i++) d[i] = 1.0;
    for (int sweep = 0, done = 0; !done && sweep < 64; sweep++) {
        done = 1;
        for (int i = 0; i < EN; i++) {
            double c = 0.0, r = 0.0;
            for (int j = 0; j < EN; j++) {
                if (j == i) continue;
                c += fabs(b[j * EN + i]);
                r += fabs(b[i * EN + j]);
            }
            if (!(c > 0.0 && r > 0.0) || !isfinite(c + r)) continue;
            double g = r / 2.0, f = 1.0, sum = c + r;
            while (c < g && f < 0x1p500) { f *= 2.0; c *= 4.0; }
            g = r * 2.0;
            while (c > g && f > 0x1p-500) { f /= 2.0; c /= 4.0; }
            if ((c + r) / f < 0.95 * sum) {
                done = 0;
                d[i] *= f;
                for (int j = 0; j < EN; j++) { b[i * EN + j] /= f; b[j * EN + i] *= f; }
            }
        }
    }
    if (expm6_core(b, e, 5) != 0) return -1;
    for (int i = 0; i < EN; i++) col[i] = d[i] * e[i] / d[5];
    return 0;
}

/*
 * hs_cylinder_step -- components/cylinder.py, DoubleActingCylinder.step (exponential Rosenbrock-Euler
 * sub-steps on the augmented matrix [[J, f], [0, 0]] dt) and what the adapter publishes of the new state
 * (components/adapters/Cylinder.py, _publish). The derivative and the published values are the Python form's
 * expressions in its order (the same floats); the Jacobian's too, except its port slopes, which reuse each
 * edge's power (port_terms: within an ulp or two); the exponential is hs_expm6 on the balanced matrix, and
 * only its last column is solved for when it needs no squaring.
 * hs_cylinder_outputs -- the published values alone, of a given state (the same code: tested to the bit).
 */
/* the cylinder's constants (DoubleActingCylinder.__init__) */
enum { C_AA, C_AB, C_VA0, C_VB0, C_BETA, C_MP, C_BP, C_FC, C_VS, C_CI, C_STROKE, C_KST, C_BST, C_CAV, C_PVAP,
       C_WCAV, C_HMAX, C_MAX_SUBSTEPS, C_COUNT };
/* the load port (components/interfaces.py, TranslationalLoadPort, in its field order) */
enum { L_F, L_K, L_B, L_M, L_Y, L_V, L_DFDT, L_TAU, L_COUNT };
/* the step's inputs: step size, the flow ports' tau_lin, the state, port A, port B, the load */
enum { CI_H = 0, CI_TAU = 1, CI_X = 2, CI_A = 6, CI_B = CI_A + P_COUNT, CI_LOAD = CI_B + P_COUNT,
       CI_COUNT = CI_LOAD + L_COUNT };
/* the outputs: the new state, then CylinderKernel.NAMES (components/adapters/kernels.py), the sub-steps */
enum { CO_X = 0, CO_PA = 4, CO_PB, CO_PL, CO_Y, CO_V, CO_VCAVA, CO_VCAVB, CO_F, CO_DPA, CO_DPB, CO_N, CO_COUNT };

typedef struct {
    const double *c, *qa, *qb, *load;
    double tau_lin;
} Cyl;

/* DoubleActingCylinder.chamber_pressure: P(p~) and dP/dp~ */
static void chamber_pressure(const double *c, double p_liq, double *p, double *slope) {
    if (c[C_CAV] == 0.0) { *p = p_liq; *slope = 1.0; return; }
    double d = p_liq - c[C_PVAP], w = c[C_WCAV];
    if (d >= w) { *p = p_liq; *slope = 1.0; return; }
    if (d <= -w) { *p = c[C_PVAP]; *slope = 0.0; return; }
    *p = c[C_PVAP] + (d + w) * (d + w) / (4.0 * w);
    *slope = (d + w) / (2.0 * w);
}

/* FlowPort._edges, .flow, .slope, .rate (the orifice form, or the linear one) */
static void edges(const double *q, double tau_lin, double tau, double *ks, double *kt) {
    double dt = tau - tau_lin;
    *ks = py_max(q[P_K_S] + q[P_DKS_DT] * dt, 0.0);
    *kt = py_max(q[P_K_T] + q[P_DKT_DT] * dt, 0.0);
}

/* FlowPort.flow, .slope and .rate at one pressure and time, together (the orifice form, or the linear one).
   The flow and the rate are FlowPort's expressions to the bit; each edge's (dp^2 + p_tr^2)^-1/4 is computed
   once for the three, and the slope's (dp^2 + p_tr^2)^-5/4 is that power over dp^2 + p_tr^2 (FlowPort.slope
   takes its own power: within an ulp or two of it; the slope enters only the step's Jacobian). */
typedef struct { double flow, slope, rate; } PortTerms;

static void port_terms(const double *q, double tau_lin, double p, double tau, PortTerms *o) {
    if (q[P_ORIFICE] != 0.0) {
        double dtau = tau - tau_lin;
        double ks, kt;
        edges(q, tau_lin, tau, &ks, &kt);
        double r2 = q[P_P_TR] * q[P_P_TR];
        double ds = q[P_P_S] - p, dt = p - q[P_P_T];
        double ss = ds * ds + r2, st = dt * dt + r2;
        double rs = pow(ss, -0.25), rt = pow(st, -0.25);
        o->flow = ks * ds * rs - kt * dt * rt;
        o->slope = -ks * ((0.5 * ds * ds + r2) * (rs / ss)) - kt * ((0.5 * dt * dt + r2) * (rt / st));
        double es = q[P_K_S] + q[P_DKS_DT] * dtau > 0.0 ? q[P_DKS_DT] : 0.0;
        double et = q[P_K_T] + q[P_DKT_DT] * dtau > 0.0 ? q[P_DKT_DT] : 0.0;
        o->rate = es * ds * rs - et * dt * rt;
        return;
    }
    o->flow = q[P_Q] + q[P_DQ_DP] * (p - q[P_P_LIN]) + q[P_DQ_DT] * (tau - tau_lin);
    o->slope = q[P_DQ_DP];
    o->rate = q[P_DQ_DT];
}

/* DoubleActingCylinder._derivative: (dp~_A, dp~_B, v') with the terms its Jacobian needs */
typedef struct { double dpa, dpb, acc, pa, sa, pb, sb, va, vb, ka, kb, da, db, dfr, kst, bst, m; PortTerms qa, qb; } Deriv;

static void cyl_derivative(const Cyl *z, double x0, double x1, double y, double v, double tau, Deriv *d) {
    const double *c = z->c, *load = z->load;
    double aa = c[C_AA], ab = c[C_AB];
    chamber_pressure(c, x0, &d->pa, &d->sa);
    chamber_pressure(c, x1, &d->pb, &d->sb);
    d->va = c[C_VA0] + aa * y;
    d->vb = c[C_VB0] - ab * y;
    d->ka = c[C_BETA] / d->va;
    d->kb = c[C_BETA] / d->vb;
    double leak = c[C_CI] * (d->pa - d->pb);
    port_terms(z->qa, z->tau_lin, d->pa, tau, &d->qa);
    port_terms(z->qb, z->tau_lin, d->pb, tau, &d->qb);
    d->dpa = d->ka * (d->qa.flow - aa * v - leak);
    d->dpb = d->kb * (d->qb.flow + ab * v + leak);
    d->da = c[C_CAV] != 0.0 ? py_max(0.0, c[C_PVAP] - x0) : 0.0;
    d->db = c[C_CAV] != 0.0 ? py_max(0.0, c[C_PVAP] - x1) : 0.0;
    d->dpa += d->da * aa * v / d->va;
    d->dpb -= d->db * ab * v / d->vb;
    /* friction */
    double th = tanh(v / c[C_VS]);
    double fr = c[C_BP] * v + c[C_FC] * th;
    d->dfr = c[C_BP] + c[C_FC] * (1.0 - th * th) / c[C_VS];
    /* stop_force */
    double fst = 0.0, stroke = c[C_STROKE];
    d->kst = 0.0; d->bst = 0.0;
    if (y > stroke) { fst = c[C_KST] * (y - stroke) + c[C_BST] * v; d->kst = c[C_KST]; d->bst = c[C_BST]; }
    else if (y < -stroke) { fst = c[C_KST] * (y + stroke) + c[C_BST] * v; d->kst = c[C_KST]; d->bst = c[C_BST]; }
    d->m = c[C_MP] + load[L_M];
    double force = load[L_F] + load[L_K] * (y - load[L_Y]) + load[L_B] * (v - load[L_V]) + load[L_DFDT] * (tau - load[L_TAU]);
    d->acc = (aa * d->pa - ab * d->pb - fr - force - fst) / d->m;
}

/* the adapter's _publish of state x (tau = h for the pressure rates) */
static void cyl_outputs(const Cyl *z, const double *x, double h, double *out) {
    const double *c = z->c;
    double pa, sa, pb, sb;
    chamber_pressure(c, x[0], &pa, &sa);
    chamber_pressure(c, x[1], &pb, &sb);
    double y = x[2], v = x[3];
    out[CO_PA] = pa; out[CO_PB] = pb; out[CO_PL] = pa - pb; out[CO_Y] = y; out[CO_V] = v;
    if (c[C_CAV] == 0.0) { out[CO_VCAVA] = 0.0; out[CO_VCAVB] = 0.0; }
    else {
        double va = c[C_VA0] + c[C_AA] * y, vb = c[C_VB0] - c[C_AB] * y;
        out[CO_VCAVA] = py_max(0.0, c[C_PVAP] - x[0]) * va / c[C_BETA];
        out[CO_VCAVB] = py_max(0.0, c[C_PVAP] - x[1]) * vb / c[C_BETA];
    }
    out[CO_F] = c[C_AA] * pa - c[C_AB] * pb - c[C_FC] * tanh(v / c[C_VS]);
    Deriv d;
    cyl_derivative(z, x[0], x[1], y, v, h, &d);
    out[CO_DPA] = d.dpa * d.sa;
    out[CO_DPB] = d.dpb * d.sb;
}

int hs_cylinder_outputs(const double *c, const double *in, double *out) {
    Cyl z = {c, in + CI_A, in + CI_B, in + CI_LOAD, in[CI_TAU]};
    for (int i = 0; i < 4; i++) out[CO_X + i] = in[CI_X + i];
    cyl_outputs(&z, in + CI_X, in[CI_H], out);
    out[CO_N] = 0.0;
    return 0;
}

int hs_cylinder_step(const double *c, const double *in, double *out) {
    Cyl z = {c, in + CI_A, in + CI_B, in + CI_LOAD, in[CI_TAU]};
    double h = in[CI_H], h_max = c[C_HMAX];
    /* integrators.substeps */
    double ratio = h_max > 0.0 ? h / h_max : INFINITY;
    if (!(ratio <= c[C_MAX_SUBSTEPS])) return -1;
    double nc = ceil(ratio - 1e-9);
    long ns = nc > 1.0 ? (long)nc : 1;
    double dt = h / (double)ns;
    double aa = c[C_AA], ab = c[C_AB], ci = c[C_CI];
    double x0 = in[CI_X], x1 = in[CI_X + 1], y = in[CI_X + 2], v = in[CI_X + 3], tau = 0.0;
    Mat aug;
    double e[EN];
    for (int i = 0; i < EN * EN; i++) aug[i] = 0.0;
    for (long i = 0; i < ns; i++) {
        Deriv d;
        cyl_derivative(&z, x0, x1, y, v, tau, &d);
        double j00 = d.ka * (d.qa.slope - ci) * d.sa;
        double j02 = -d.dpa * aa / d.va;
        double j03 = -d.ka * aa;
        double j11 = d.kb * (d.qb.slope - ci) * d.sb;
        double j12 = d.dpb * ab / d.vb;
        double j13 = d.kb * ab;
        if (d.da > 0.0) {
            j00 -= aa * v / d.va;
            j02 -= d.da * aa * v * aa / (d.va * d.va);
            j03 += d.da * aa / d.va;
        }
        if (d.db > 0.0) {
            j11 += ab * v / d.vb;
            j12 -= d.db * ab * v * ab / (d.vb * d.vb);
            j13 -= d.db * ab / d.vb;
        }
        double *r0 = aug, *r1 = aug + EN, *r2 = aug + 2 * EN, *r3 = aug + 3 * EN;
        r0[0] = j00 * dt; r0[1] = d.ka * ci * d.sb * dt; r0[2] = j02 * dt; r0[3] = j03 * dt;
        r0[4] = d.ka * d.qa.rate * dt; r0[5] = d.dpa * dt;
        r1[0] = d.kb * ci * d.sa * dt; r1[1] = j11 * dt; r1[2] = j12 * dt; r1[3] = j13 * dt;
        r1[4] = d.kb * d.qb.rate * dt; r1[5] = d.dpb * dt;
        r2[3] = dt; r2[5] = v * dt;
        r3[0] = aa / d.m * d.sa * dt; r3[1] = -ab / d.m * d.sb * dt;
        r3[2] = -(z.load[L_K] + d.kst) / d.m * dt; r3[3] = -(d.dfr + z.load[L_B] + d.bst) / d.m * dt;
        r3[4] = -z.load[L_DFDT] / d.m * dt; r3[5] = d.acc * dt;
        aug[4 * EN + 5] = dt;
        if (expm6_last_column_balanced(aug, e) != 0) return -1;
        x0 += e[0]; x1 += e[1]; y += e[2]; v += e[3]; tau += e[4];
    }
    out[CO_X] = x0; out[CO_X + 1] = x1; out[CO_X + 2] = y; out[CO_X + 3] = v;
    cyl_outputs(&z, out + CO_X, h, out);
    for (int i = 0; i < CO_N; i++) if (!isfinite(out[i])) return -1;
    out[CO_N] = (double)ns;
    return 0;
}

/*
 * The native steps: an FMU's whole step in C, called by the guard (components/native/guard_common.h, "the
 * native step") on the exchange block without entering Python.  Each is the adapter's step with its kernel
 * (the adapters in components/adapters: advance, and HydroSlave.do_step around it), the same floats to the bit
 * (tests/fmu/native_test.py runs every FMU with and without them).  ``mem`` is kept by the adapter
 * (components/adapters/base.py, "native"): a header, then where each input is read in the block (``gather``:
 * value references), where each output goes (``scatter``), then the ``body``: the kernel's constants and the
 * step's state, written by the adapter after each of its own steps (``NM_READY`` = 1: the body is current).
 * A native step returns 0 when it took the step (outputs in the block, state in the body, ``NM_TIME`` the
 * step's end) and 1 when it declines it, with nothing changed: a step size that is not positive and finite,
 * a valve step of a size it has no discretisation of, a value the adapter would refuse, a kernel that
 * declines, an output that is not finite.  The guard then has Python take the step, which says why.
 */
enum { NM_READY, NM_TIME, NM_SPARE, NM_GATHER, NM_SCATTER, NM_BODY, NM_HEADER = 8 };

#define NATIVE_BEGIN                                                                                   \
    if (!(h > 0.0 && h < INFINITY)) return 1;                                                          \
    const double *gather = mem + (long)mem[NM_GATHER], *scatter = mem + (long)mem[NM_SCATTER];         \
    double *body = mem + (long)mem[NM_BODY];                                                           \
    (void)gather; (void)scatter; (void)body; (void)block;
#define IN(k) block[(long)gather[k]]
#define OUT(k) block[(long)scatter[k]]

/* components/interfaces.py, evaluation_offset: min(max(t_q - t, 0.0), h) with Python's min and max */
static double evaluation_offset(double t_q, double t, double h) {
    double d = t_q - t;
    double m = 0.0 > d ? 0.0 : d;
    return h < m ? h : m;
}

static int all_finite(const double *v, int n) {
    for (int i = 0; i < n; i++) if (!isfinite(v[i])) return 0;
    return 1;
}

/* Cylinder: gather t_Q, t_F, then port A and port B (FlowPort's fields without tau_lin), then the load port's
   fields without tau; scatter CylinderKernel.NAMES; body the constants (C_COUNT), then the state (4) */
enum { NCYL_TQ, NCYL_TF, NCYL_PORTS, NCYL_GATHER = NCYL_PORTS + 2 * P_COUNT + L_TAU };
int hs_native_cylinder(double *mem, double *block, double t, double h) {
    NATIVE_BEGIN
    double in[CI_COUNT], out[CO_COUNT];
    in[CI_H] = h;
    in[CI_TAU] = evaluation_offset(IN(NCYL_TQ), t, h);
    for (int i = 0; i < 4; i++) in[CI_X + i] = body[C_COUNT + i];
    for (int k = 0; k < 2 * P_COUNT + L_TAU; k++) in[CI_A + k] = IN(NCYL_PORTS + k);
    in[CI_LOAD + L_TAU] = evaluation_offset(IN(NCYL_TF), t, h);
    if (in[CI_LOAD + L_M] < 0.0) return 1;              /* refused by the adapter, with its message */
    if (hs_cylinder_step(body, in, out) != 0) return 1;
    for (int i = 0; i < CO_N - CO_PA; i++) OUT(i) = out[CO_PA + i];
    for (int i = 0; i < 4; i++) body[C_COUNT + i] = out[CO_X + i];
    mem[NM_TIME] = t + h;
    return 0;
}

/* ProportionalValve: gather v_i, p_A, p_B, dpA_dt, dpB_dt, dvi_dt; scatter PressureValveKernel.NAMES, then
   t_Q; body the constants (W_COUNT), the spool (2), the slot of the last step, then NVALVE_SLOTS
   discretisations, each its step size and its 8 values.  A master's step sizes t_(k+1) - t_k differ in their
   last bits: 14 distinct sizes in 4000 steps of 0.1 ms, 19 in 100000; the Python form keeps one discretisation
   per size too, and makes each (a 4x4 exponential) in the adapter's own step when it is new. */
enum { NVALVE_SPOOL = W_COUNT, NVALVE_LAST = W_COUNT + 2, NVALVE_SLOT0 = W_COUNT + 3, NVALVE_SLOTS = 32,
       NVALVE_SLOT = 9 };
int hs_native_pressure_valve(double *mem, double *block, double t, double h) {
    NATIVE_BEGIN
    const double *disc = NULL;
    int last = (int)body[NVALVE_LAST];
    for (int j = 0; j < NVALVE_SLOTS && disc == NULL; j++) {     /* from the last step's slot on */
        int k = (last + j) % NVALVE_SLOTS;
        const double *slot = body + NVALVE_SLOT0 + k * NVALVE_SLOT;
        if (memcmp(slot, &h, sizeof(double)) == 0) {
            disc = slot + 1;
            body[NVALVE_LAST] = (double)k;      /* where the next search starts: no result depends on it */
        }
    }
    if (disc == NULL) return 1;                 /* a step size without its discretisation yet */
    double in[WI_COUNT], out[WO_COUNT];
    for (int i = 0; i < 8; i++) in[WI_P11 + i] = disc[i];
    in[WI_XS] = body[NVALVE_SPOOL];
    in[WI_VS] = body[NVALVE_SPOOL + 1];
    for (int k = 0; k < 6; k++) in[WI_VI + k] = IN(k);
    hs_pressure_valve_step(body, in, out);
    double t_q = t + h;
    if (!all_finite(out, WO_COUNT) || !isfinite(t_q)) return 1;
    for (int i = 0; i < WO_COUNT; i++) OUT(i) = out[i];
    OUT(WO_COUNT) = t_q;
    body[NVALVE_SPOOL] = out[WO_XS];
    body[NVALVE_SPOOL + 1] = out[WO_VS];
    mem[NM_TIME] = t_q;
    return 0;
}

/* TranslationalLoad (components/loads.py, TranslationalLoad.port with ahead = h): gather y, v, F_ext,
   dFext_dt; scatter F_load, k_load, b_load, m_load, y_lin, v_lin, dF_dt, t_F; body k, b, m, y0 */
int hs_native_translational_load(double *mem, double *block, double t, double h) {
    NATIVE_BEGIN
    double y = IN(0), v = IN(1), f_ext = IN(2), df_ext_dt = IN(3);
    double k = body[0], b = body[1], m = body[2], y0 = body[3];
    double o[8];
    o[0] = k * (y - y0) + b * v + (f_ext + df_ext_dt * h);
    o[1] = k; o[2] = b; o[3] = m; o[4] = y; o[5] = v; o[6] = df_ext_dt; o[7] = t + h;
    if (!all_finite(o, 8)) return 1;
    for (int i = 0; i < 8; i++) OUT(i) = o[i];
    mem[NM_TIME] = t + h;
    return 0;
}

/* SignalSource (components/sources.py, signal and signal_rate at the step's end): scatter y, dy_dt; body
   the kind, then value, initial, final, time, start, stop, rate, amplitude, frequency, offset, phase,
   2 pi frequency and the switching tolerance (components/sources.py: angular_frequency, TIME_TOLERANCE) */
enum { SK_KIND, SK_VALUE, SK_INITIAL, SK_FINAL, SK_TIME, SK_START, SK_STOP, SK_RATE, SK_AMP, SK_FREQ, SK_OFFSET,
       SK_PHASE, SK_W, SK_TOL, SK_COUNT };
static int source_values(const double *p, double t, double *y, double *dy) {
    double tol = p[SK_TOL];
    switch ((int)p[SK_KIND]) {
    case 0:
        *y = p[SK_VALUE]; *dy = 0.0; return 0;
    case 1:
        *y = t >= p[SK_TIME] - tol ? p[SK_FINAL] : p[SK_INITIAL]; *dy = 0.0; return 0;
    case 2: {
        double start = p[SK_START], stop = p[SK_STOP];
        double a = start > t ? start : t;          /* max(t, start) */
        double b = stop < a ? stop : a;            /* min(..., stop) */
        *y = p[SK_INITIAL] + p[SK_RATE] * (b - start);
        *dy = start - tol <= t && t < stop - tol ? p[SK_RATE] : 0.0;
        return 0;
    }
    case 3: {
        double amp = p[SK_AMP], w = p[SK_W], start = p[SK_START], phase = p[SK_PHASE];
        *y = t < start - tol ? p[SK_OFFSET] : p[SK_OFFSET] + amp * sin(w * (t - start) + phase);
        *dy = t < start - tol ? 0.0 : amp * w * cos(w * (t - start) + phase);
        return 0;
    }
    case 4: {
        double amp = p[SK_AMP], t0 = p[SK_TIME];
        if (p[SK_FREQ] == 0.0) { *y = t >= t0 - tol ? amp : 0.0; *dy = 0.0; return 0; }
        double w = p[SK_W];
        *y = t >= t0 - tol ? amp * sin(w * (t - t0)) : 0.0;
        *dy = t < t0 - tol ? 0.0 : amp * w * cos(w * (t - t0) + 0.0);
        return 0;
    }
    default:
        return 1;
    }
}
int hs_native_signal_source(double *mem, double *block, double t, double h) {
    NATIVE_BEGIN
    double te = t + h, y, dy;
    if (source_values(body, te, &y, &dy) != 0 || !isfinite(y) || !isfinite(dy)) return 1;
    OUT(0) = y;
    OUT(1) = dy;
    mem[NM_TIME] = te;
    return 0;
}

/* GearMotor (components/adapters/GearMotor.py, advance and _outputs): gather t_Q, port A, port B (FlowPort's
   fields without tau_lin), then T_L, b_load, J_load, omega_lin; scatter omega, p_A, p_B, p_L, theta, torque,
   dpA_dt, dpB_dt; body the constants (M_COUNT), then the state (4: omega, p_A, p_B, theta) */
enum { NMOT_TQ, NMOT_PORTS, NMOT_GATHER = NMOT_PORTS + 2 * P_COUNT + 4 };
int hs_native_gear_motor(double *mem, double *block, double t, double h) {
    NATIVE_BEGIN
    double in[I_COUNT], out[O_COUNT], o[8];
    in[I_H] = h;
    in[I_TAU] = evaluation_offset(IN(NMOT_TQ), t, h);
    for (int i = 0; i < 4; i++) in[I_X + i] = body[M_COUNT + i];
    for (int k = 0; k < 2 * P_COUNT + 4; k++) in[I_A + k] = IN(NMOT_PORTS + k);
    if (in[I_LOAD + 2] < 0.0) return 1;                 /* J_load < 0: refused by the adapter, with its message */
    if (hs_gear_motor_step(body, in, out) != 0) return 1;
    o[0] = out[O_X]; o[1] = out[O_X + 1]; o[2] = out[O_X + 2];
    o[3] = o[1] - o[2];
    o[4] = out[O_X + 3];
    o[5] = body[M_DM] * o[3];
    o[6] = out[O_DPA]; o[7] = out[O_DPB];
    if (!all_finite(o, 8)) return 1;
    for (int i = 0; i < 8; i++) OUT(i) = o[i];
    for (int i = 0; i < 4; i++) body[M_COUNT + i] = out[O_X + i];
    mem[NM_TIME] = t + h;
    return 0;
}

/* Servovalve (components/adapters/Servovalve.py, advance): gather u, du_dt, p_A, p_B; scatter
   ServovalveKernel.NAMES without the spool, then t_Q; body the constants (V_COUNT), then the spool */
int hs_native_servovalve(double *mem, double *block, double t, double h) {
    NATIVE_BEGIN
    double in[VI_COUNT], out[VO_COUNT];
    in[VI_SPOOL] = body[V_COUNT];
    in[VI_U] = IN(0); in[VI_DU_DT] = IN(1); in[VI_H] = h; in[VI_PA] = IN(2); in[VI_PB] = IN(3);
    hs_servovalve_step(body, in, out);
    double t_q = t + h;
    if (!all_finite(out, VO_COUNT) || !isfinite(t_q)) return 1;
    for (int i = VO_XV; i < VO_COUNT; i++) OUT(i - VO_XV) = out[i];
    OUT(VO_COUNT - VO_XV) = t_q;
    body[V_COUNT] = out[VO_SPOOL];
    mem[NM_TIME] = t_q;
    return 0;
}

/* RotationalLoad (components/loads.py, RotationalLoad.port at the step's end): gather omega, T_ext; scatter
   T_L, b_load, J_load, omega_lin; body the step torque, the base torque, the switching instants (as the Python
   form keeps them: TIME_TOLERANCE early), the damping and the inertia */
int hs_native_rotational_load(double *mem, double *block, double t, double h) {
    NATIVE_BEGIN
    double te = t + h, omega = IN(0), t_ext = IN(1);
    double profile = body[2] <= te && te < body[3] ? body[0] : body[1];
    double o[4] = {profile + t_ext + body[4] * omega, body[4], body[5], omega};
    if (!all_finite(o, 4)) return 1;
    for (int i = 0; i < 4; i++) OUT(i) = o[i];
    mem[NM_TIME] = te;
    return 0;
}

/* A sampled controller between its samples (components/controllers.py, SampledController.advance with no
   instant due in [t, t+h), SampleClock.is_due): the step holds every output, which the block holds already.
   A step with an instant due is declined: Python takes the sample.  Body: the clock's t0, k and T_s, and
   TIME_TOLERANCE; written by the adapter after each of its own steps (after its first, which retakes the
   provisional sample of the initialisation). */
int hs_native_sampled_hold(double *mem, double *block, double t, double h) {
    NATIVE_BEGIN
    double next = body[0] + body[1] * body[2];
    double span = fabs(t) + h;
    double tol = body[3] * (1.0 > span ? 1.0 : span);   /* TIME_TOLERANCE * max(1.0, |t| + h) */
    if (next < t + h - tol) return 1;                   /* a sample is due */
    mem[NM_TIME] = t + h;
    return 0;
}
