/*
 * NativeTdc: the discrete time-delay control law of eq. (23) in C, FMI 2.0 or 3.0 co-simulation, no Python.
 *
 * A port of fmus/tdc_controller/tdc_law.py (TdcLaw.sample), fmus/common/sample_clock.py and the
 * doStep checks of fmus/common/sampled_controller.py, operation by operation, so that it agrees
 * with TdcController to rounding. Timing: doStep(t, h) samples acc_meas_V (its value at t) and the
 * outputs are the command for [t, t+h]. See docs/native.md and docs/controller.md.
 */
#include "NativeTdc_vars.h"

#include <math.h>

typedef struct {
    STATE_VARIABLES;
    /* the law's memory (tdc_law.STATE_FIELDS) */
    int started;
    double a, v, jerk, hhat, u, vp, v_valve;
    /* the sample clock */
    int has_t0;
    double t0;
    long long n_next;
    int warned_slow;
} State;

#include FMI_COMMON

static void publish(State *s) {
    s->r[R_u_valve_V] = s->v_valve;
    s->r[R_H_hat_V] = s->hhat;
    s->r[R_u_dyn_V] = s->u;
    s->r[R_u_prime_V] = s->vp;
    s->r[R_vel_est] = s->v;
    s->r[R_acc_est] = s->a;
    s->r[R_jerk_est] = s->jerk;
}

static void model_defaults(State *s) {
    memset(s, 0, sizeof *s);
    memcpy(s->r, START_REAL, sizeof s->r);
    memcpy(s->i, START_INT, sizeof s->i);
    memcpy(s->b, START_BOOL, sizeof s->b);
    publish(s);
}

static int model_exit_init(Instance *c) {
    (void)c;
    return ST_OK;
}

/* TdcLaw.sample: one sampling instant with period L. */
static void sample(State *s, double acc_volts, double L) {
    const double *r = s->r;
    double Mbar = r[R_M_bar_prime], zeta = r[R_zeta_des], f_n = r[R_f_des], a_leak = r[R_f_leak];
    double a = acc_volts / r[R_acc_sens];
    double a_prev, jerk_prev, v_prev, vp_prev;
    if (!s->started) {
        s->started = 1;
        a_prev = a;
        jerk_prev = 0.0;
        v_prev = 0.0;
        vp_prev = 0.0;
    } else {
        a_prev = s->a;
        jerk_prev = s->jerk;
        v_prev = s->v;
        vp_prev = s->vp;
    }
    double half_aL = PI * a_leak * L; /* (2 pi a_leak) L / 2 */
    double v = ((1.0 - half_aL) * v_prev + 0.5 * L * (a + a_prev)) / (1.0 + half_aL);
    double jerk = (a - a_prev) / L;
    double j = s->i[I_jerk_delay] == 0 ? jerk : jerk_prev;
    double w_n = 2.0 * PI * f_n;
    double hhat = vp_prev - Mbar * j;
    double u = Mbar * (-2.0 * zeta * w_n * a - w_n * w_n * v);
    double vp, v_valve;
    if (s->b[B_enabled]) {
        vp = hhat + u + r[R_u_level_V]; /* the levelling command, added so the TDE does not cancel it */
        double rr = s->b[B_valve_inversion] ? r[R_tau_valve] / L : 0.0;
        double vc = vp + rr * (vp - vp_prev);
        double lim = r[R_u_max];
        if (vc > lim || vc < -lim) {
            v_valve = vc > 0.0 ? lim : -lim;
            /* anti-windup: the V'_c consistent with the applied command */
            vp = (v_valve + rr * vp_prev) / (1.0 + rr);
        } else {
            v_valve = vc;
        }
    } else {
        vp = 0.0;
        v_valve = 0.0;
    }
    s->a = a;
    s->v = v;
    s->jerk = jerk;
    s->vp = vp;
    s->hhat = hhat;
    s->u = u;
    s->v_valve = v_valve;
    publish(s);
}

/* SampleClock.due: take a sample at this doStep? */
static int due(Instance *c, double t, double h, double period) {
    State *s = &c->s;
    if (!s->has_t0) {
        s->has_t0 = 1;
        s->t0 = t;
        s->n_next = 0;
    }
    if (h > period * (1.0 + 1e-9) && !s->warned_slow) {
        s->warned_slow = 1;
        log_msg(c, ST_WARNING,
                "%s: communication step %g > T_sample %g: the controller samples at most once per doStep, "
                "still with L = T_sample in the law", MODEL_NAME, h, period);
    }
    double t_next = s->t0 + (double)s->n_next * period;
    double scale = period > fabs(t_next) ? period : fabs(t_next);
    if (t < t_next - 1e-9 * scale) return 0;
    long long n_now = (long long)floor((t - s->t0) / period + 1e-9);
    s->n_next = (s->n_next > n_now ? s->n_next : n_now) + 1;
    return 1;
}

static int model_do_step(Instance *c, double t, double h) {
    State *s = &c->s;
    double acc = s->r[R_acc_meas_V];
    if (!isfinite(acc)) {
        log_msg(c, ST_ERROR, "%s: non-finite acc_meas_V = %g at t = %g", MODEL_NAME, acc, t);
        return ST_ERROR;
    }
    if (s->i[I_jerk_delay] != 0 && s->i[I_jerk_delay] != 1) {
        log_msg(c, ST_ERROR, "%s: jerk_delay must be 0 or 1, got %d", MODEL_NAME, s->i[I_jerk_delay]);
        return ST_ERROR;
    }
    if (!(h > 0.0)) {
        log_msg(c, ST_ERROR, "%s: step size must be > 0, got %g", MODEL_NAME, h);
        return ST_ERROR;
    }
    double period = s->r[R_T_sample];
    if (period <= 0.0) {
        sample(s, acc, h);
        return ST_OK;
    }
    int take = due(c, t, h, period);
    if (take) sample(s, acc, period);
    return ST_OK;
}
