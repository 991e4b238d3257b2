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
