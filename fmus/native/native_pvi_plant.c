/*
 * NativePviPlant: the PviPlant physics in C, FMI 2.0 co-simulation, no Python.
 *
 * A port of fmus/pvi_plant/pvi_plant_model.py with its default model: linear chamber of eq. (2),
 * no Dahl hysteresis, exact discretization of the linear model (integrator 0/2 of the Python plant).
 * The matrix exponential, the output equations, the ADC quantization and the noise generator
 * (CPython's MT19937 seeding, random() and random.gauss) follow the Python code operation by
 * operation, so the two agree to rounding (compiled with -ffp-contract=off). The Python plant's
 * nonlinear chamber, hysteresis and RK4 integrator are not ported and not exposed. docs/native.md.
 */
#include VARS_HEADER

#include <math.h>
#include <stdint.h>

#define MT_N 624
#define MT_M 397

typedef struct {
    STATE_VARIABLES;
    /* coefficients derived from the parameters (configure) */
    double m, Ap, Vt, P0, RT, n, kd, cd, tau, K, vlim, sens, noise, range, lsb, Bp, Cq, m_gas0;
    int bits;
    double code_max, code_min;
    /* dynamic states: deviations from static equilibrium */
    double x, v, p, q, dm, Fh;
    /* rows of exp(M h) for the five dynamic states, for the last step size h */
    int have_phi;
    double phi_h;
    double phi[5][10];
    /* CPython's random.Random: MT19937 state and the gauss() spare value */
    uint32_t mt[MT_N];
    int mti;
    int has_gauss_next;
    double gauss_next;
} State;

#include "fmi2_common.h"

/* ---- CPython's Mersenne Twister (Modules/_randommodule.c) and random.gauss (Lib/random.py) ---- */

static void mt_init_genrand(State *s, uint32_t seed) {
    s->mt[0] = seed;
    for (int i = 1; i < MT_N; i++) s->mt[i] = 1812433253u * (s->mt[i - 1] ^ (s->mt[i - 1] >> 30)) + (uint32_t)i;
    s->mti = MT_N;
}

/* random.seed(n) for an int n: init_by_array with the 32-bit words of abs(n) (one word here). */
static void mt_seed(State *s, int seed) {
    uint32_t key = seed < 0 ? (uint32_t)(-(int64_t)seed) : (uint32_t)seed;
    mt_init_genrand(s, 19650218u);
    int i = 1, j = 0;
    for (int k = MT_N; k; k--) {
        s->mt[i] = (s->mt[i] ^ ((s->mt[i - 1] ^ (s->mt[i - 1] >> 30)) * 1664525u)) + key + (uint32_t)j;
        i++;
        j++;
        if (i >= MT_N) {
            s->mt[0] = s->mt[MT_N - 1];
            i = 1;
        }
        if (j >= 1) j = 0;
    }
    for (int k = MT_N - 1; k; k--) {
        s->mt[i] = (s->mt[i] ^ ((s->mt[i - 1] ^ (s->mt[i - 1] >> 30)) * 1566083941u)) - (uint32_t)i;
        i++;
        if (i >= MT_N) {
            s->mt[0] = s->mt[MT_N - 1];
            i = 1;
        }
    }
    s->mt[0] = 0x80000000u;
    s->has_gauss_next = 0;
    s->gauss_next = 0.0;
}

static uint32_t mt_next(State *s) {
    static const uint32_t mag01[2] = {0x0u, 0x9908b0dfu};
    uint32_t y;
    if (s->mti >= MT_N) {
        int kk;
        for (kk = 0; kk < MT_N - MT_M; kk++) {
            y = (s->mt[kk] & 0x80000000u) | (s->mt[kk + 1] & 0x7fffffffu);
            s->mt[kk] = s->mt[kk + MT_M] ^ (y >> 1) ^ mag01[y & 0x1u];
        }
        for (; kk < MT_N - 1; kk++) {
            y = (s->mt[kk] & 0x80000000u) | (s->mt[kk + 1] & 0x7fffffffu);
            s->mt[kk] = s->mt[kk + (MT_M - MT_N)] ^ (y >> 1) ^ mag01[y & 0x1u];
        }
        y = (s->mt[MT_N - 1] & 0x80000000u) | (s->mt[0] & 0x7fffffffu);
        s->mt[MT_N - 1] = s->mt[MT_M - 1] ^ (y >> 1) ^ mag01[y & 0x1u];
        s->mti = 0;
    }
    y = s->mt[s->mti++];
    y ^= (y >> 11);
    y ^= (y << 7) & 0x9d2c5680u;
    y ^= (y << 15) & 0xefc60000u;
    y ^= (y >> 18);
    return y;
}

static double mt_random(State *s) {
    uint32_t a = mt_next(s) >> 5, b = mt_next(s) >> 6;
    return (a * 67108864.0 + b) * (1.0 / 9007199254740992.0);
}

static double gauss(State *s, double mu, double sigma) {
    double z;
    if (s->has_gauss_next) {
        z = s->gauss_next;
        s->has_gauss_next = 0;
    } else {
        double x2pi = mt_random(s) * (2.0 * PI);
        double g2rad = sqrt(-2.0 * log(1.0 - mt_random(s)));
        z = cos(x2pi) * g2rad;
        s->gauss_next = sin(x2pi) * g2rad;
        s->has_gauss_next = 1;
    }
    return mu + z * sigma;
}

/* ---- matrix exponential: pvi_plant_model.expm, step by step (balancing, scaling, Taylor) ---- */

#define NA 10

static void matmul(double a[NA][NA], double b[NA][NA], double out[NA][NA]) {
    double tmp[NA][NA];
    for (int i = 0; i < NA; i++)
        for (int j = 0; j < NA; j++) {
            double sum = 0.0;
            for (int k = 0; k < NA; k++) sum += a[i][k] * b[k][j];
            tmp[i][j] = sum;
        }
    memcpy(out, tmp, sizeof tmp);
}

static void expm(double a[NA][NA], double out[NA][NA]) {
    const int n = NA;
    double b[NA][NA], d[NA];
    memcpy(b, a, sizeof b);
    for (int i = 0; i < n; i++) d[i] = 1.0;
    for (int sweep = 0; sweep < 100; sweep++) {
        int done = 1;
        for (int i = 0; i < n; i++) {
            double c = 0.0, r = 0.0;
            for (int j = 0; j < n; j++)
                if (j != i) c += fabs(b[j][i]);
            for (int j = 0; j < n; j++)
                if (j != i) r += fabs(b[i][j]);
            if (c == 0.0 || r == 0.0) continue;
            double s = c + r, f = 1.0, g = r / 2.0;
            while (c < g) {
                f *= 2.0;
                c *= 4.0;
            }
            g = r * 2.0;
            while (c > g) {
                f /= 2.0;
                c /= 4.0;
            }
            if ((c + r) / f < 0.95 * s) {
                done = 0;
                d[i] *= f;
                for (int j = 0; j < n; j++) {
                    b[i][j] /= f;
                    b[j][i] *= f;
                }
            }
        }
        if (done) break;
    }
    double norm = 0.0;
    for (int j = 0; j < n; j++) {
        double col = 0.0;
        for (int i = 0; i < n; i++) col += fabs(b[i][j]);
        if (j == 0 || col > norm) norm = col;
    }
    int squarings = 0;
    if (norm > 0.5) {
        squarings = (int)ceil(log2(norm / 0.5));
        if (squarings < 0) squarings = 0;
    }
    double scale = ldexp(1.0, -squarings);
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) b[i][j] *= scale;
    double result[NA][NA], term[NA][NA];
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) result[i][j] = term[i][j] = (i == j) ? 1.0 : 0.0;
    for (int k = 1; k < 40; k++) {
        matmul(term, b, term);
        double big = 0.0;
        for (int i = 0; i < n; i++)
            for (int j = 0; j < n; j++) {
                term[i][j] /= (double)k;
                result[i][j] += term[i][j];
                if (fabs(term[i][j]) > big) big = fabs(term[i][j]);
            }
        if (big < 1e-20) break;
    }
    for (int k = 0; k < squarings; k++) matmul(result, result, result);
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) out[i][j] = result[i][j] * d[i] / d[j];
}

/* ---- the model ---- */

/* Checks of pvi_plant_model.validate for the exposed parameters; writes a message, returns 0 if bad. */
static int validate(const State *s, char *msg, size_t size) {
    static const int positive[] = {R_mass, R_A_eff, R_V_0, R_p_0, R_R_air, R_T_air, R_kappa, R_tau_valve, R_adc_range};
    static const int nonneg[] = {R_k_membrane, R_c_membrane, R_u_valve_max, R_acc_noise_rms};
    static const int finite[] = {R_K_valve, R_acc_sens, R_z_payload_0};
    size_t used = 0;
    msg[0] = '\0';
#define PROBLEM(...)                                                                       \
    do {                                                                                   \
        if (used < size) used += (size_t)snprintf(msg + used, size - used, "%s", used ? "; " : ""); \
        if (used < size) used += (size_t)snprintf(msg + used, size - used, __VA_ARGS__);   \
    } while (0)
    for (size_t k = 0; k < sizeof positive / sizeof *positive; k++) {
        double v = s->r[positive[k]];
        if (!isfinite(v)) PROBLEM("%s=%g is not a finite number", NAME_REAL[positive[k]], v);
        else if (v <= 0) PROBLEM("%s=%.17g must be > 0", NAME_REAL[positive[k]], v);
    }
    for (size_t k = 0; k < sizeof nonneg / sizeof *nonneg; k++) {
        double v = s->r[nonneg[k]];
        if (!isfinite(v)) PROBLEM("%s=%g is not a finite number", NAME_REAL[nonneg[k]], v);
        else if (v < 0) PROBLEM("%s=%.17g must be >= 0", NAME_REAL[nonneg[k]], v);
    }
    for (size_t k = 0; k < sizeof finite / sizeof *finite; k++) {
        double v = s->r[finite[k]];
        if (!isfinite(v)) PROBLEM("%s=%g is not a finite number", NAME_REAL[finite[k]], v);
    }
    if (s->i[I_adc_bits] < 0 || s->i[I_adc_bits] > 32)
        PROBLEM("adc_bits=%d must be in 0..32 (0 = no quantization)", s->i[I_adc_bits]);
#undef PROBLEM
    return used == 0;
}

static void configure(State *s) {
    const double *r = s->r;
    s->m = r[R_mass];
    s->Ap = r[R_A_eff];
    s->Vt = r[R_V_0];
    s->P0 = r[R_p_0];
    s->RT = r[R_R_air] * r[R_T_air];
    s->n = r[R_kappa];
    s->kd = r[R_k_membrane];
    s->cd = r[R_c_membrane];
    s->tau = r[R_tau_valve];
    s->K = r[R_K_valve];
    s->vlim = r[R_u_valve_max];
    s->sens = r[R_acc_sens];
    s->noise = r[R_acc_noise_rms];
    s->bits = s->i[I_adc_bits];
    s->range = r[R_adc_range];
    s->Bp = s->n * s->Ap * s->P0 / s->Vt;
    s->Cq = s->n * s->RT / s->Vt;
    s->m_gas0 = s->P0 * s->Vt / s->RT;
    if (s->bits > 0) {
        s->lsb = 2.0 * s->range / ldexp(1.0, s->bits);
        s->code_max = ldexp(1.0, s->bits - 1) - 1.0;
        s->code_min = -ldexp(1.0, s->bits - 1);
    } else {
        s->lsb = 0.0;
    }
    s->have_phi = 0;
    s->dirty = 0;
}

static void outputs(State *s, double x_b, double v_b, double F_d) {
    double F_dia = -s->kd * (s->x - x_b) - s->cd * (s->v - v_b) + s->Fh;
    double a = (s->Ap * s->p + F_d + F_dia) / s->m;
    s->r[R_F_membrane] = F_dia;
    s->r[R_acc_payload] = a;
    s->r[R_vel_payload] = s->v;
    s->r[R_z_payload] = s->x;
    s->r[R_p_chamber] = s->P0 + s->p;
    s->r[R_mdot_in] = s->q;
    s->r[R_m_air] = s->m_gas0 + s->dm;
    double y = s->sens * a;
    if (s->noise > 0.0) y += gauss(s, 0.0, s->noise);
    double rng = s->range;
    if (s->lsb != 0.0) {
        /* nearbyint rounds half to even, as Python's round() */
        double c = (-rng <= y && y <= rng) ? nearbyint(y / s->lsb) : (y > 0 ? s->code_max : s->code_min);
        if (c > s->code_max) c = s->code_max;
        else if (c < s->code_min) c = s->code_min;
        y = c * s->lsb;
    } else if (y > rng) {
        y = rng;
    } else if (y < -rng) {
        y = -rng;
    }
    s->r[R_acc_meas_V] = y;
}

static void reset(State *s) {
    mt_seed(s, s->i[I_noise_seed]);
    double x0 = s->r[R_z_payload_0], x_b = s->r[R_z_base];
    s->x = x0;
    s->v = 0.0;
    s->p = -s->Bp * (x0 - x_b);
    s->q = 0.0;
    s->dm = 0.0;
    s->Fh = 0.0;
    outputs(s, x_b, s->r[R_dz_base], s->r[R_F_dist]);
}

static void transition(State *s, double h) {
    if (s->have_phi && s->phi_h == h) return;
    double M[NA][NA], E[NA][NA];
    memset(M, 0, sizeof M);
    double m = s->m, kd = s->kd, cd = s->cd;
    M[0][1] = 1.0;
    M[1][0] = -kd / m, M[1][1] = -cd / m, M[1][2] = s->Ap / m;
    M[1][6] = 1.0 / m, M[1][7] = kd / m, M[1][8] = cd / m;
    M[2][1] = -s->Bp, M[2][3] = s->Cq, M[2][8] = s->Bp;
    M[3][3] = -1.0 / s->tau, M[3][5] = s->K / s->tau;
    M[4][3] = 1.0;
    M[7][8] = 1.0; /* dx_b/ds = v_b */
    M[8][9] = 1.0; /* dv_b/ds = a_b */
    for (int i = 0; i < NA; i++)
        for (int j = 0; j < NA; j++) M[i][j] *= h;
    expm(M, E);
    for (int i = 0; i < 5; i++)
        for (int j = 0; j < NA; j++) s->phi[i][j] = E[i][j];
    s->phi_h = h;
    s->have_phi = 1;
}

static void model_defaults(State *s) {
    memset(s, 0, sizeof *s);
    memcpy(s->r, START_REAL, sizeof s->r);
    memcpy(s->i, START_INT, sizeof s->i);
    memcpy(s->b, START_BOOL, sizeof s->b);
    configure(s);
    reset(s);
}

static fmi2Status model_exit_init(Instance *c) {
    State *s = &c->s;
    char msg[800];
    if (!validate(s, msg, sizeof msg)) {
        s->failed = 1;
        log_msg(c, fmi2Error, "invalid %s parameters: %s", MODEL_NAME, msg);
        return fmi2Error;
    }
    configure(s);
    reset(s);
    s->failed = 0;
    return fmi2OK;
}

static fmi2Status model_do_step(Instance *c, double t, double h) {
    State *s = &c->s;
    char msg[800];
    if (s->dirty) {
        if (!validate(s, msg, sizeof msg)) {
            s->failed = 1;
            log_msg(c, fmi2Error, "invalid %s parameters: %s", MODEL_NAME, msg);
            return fmi2Error;
        }
        configure(s);
    }
    if (s->failed) {
        log_msg(c, fmi2Error, "cannot step: the plant failed before");
        return fmi2Error;
    }
    double V_valve = s->r[R_u_valve_V], x_b = s->r[R_z_base], v_b = s->r[R_dz_base], a_b = s->r[R_ddz_base];
    double F_d = s->r[R_F_dist];
    if (h > 0.0) {
        double lim = s->vlim;
        double Vc = V_valve > lim ? lim : (V_valve < -lim ? -lim : V_valve);
        transition(s, h);
        double u[NA] = {s->x, s->v, s->p, s->q, s->dm, Vc, F_d, x_b, v_b, a_b};
        double next[5];
        for (int i = 0; i < 5; i++) {
            double sum = 0.0;
            for (int j = 0; j < NA; j++) sum += s->phi[i][j] * u[j];
            next[i] = sum;
        }
        s->x = next[0], s->v = next[1], s->p = next[2], s->q = next[3], s->dm = next[4];
        if (!isfinite(s->x + s->v + s->p + s->q + s->dm + s->Fh)) {
            s->failed = 1;
            log_msg(c, fmi2Error, "non-finite plant state at t=%.9g s: z_payload=%g, vel_payload=%g, p-p_0=%g",
                    t + h, s->x, s->v, s->p);
            return fmi2Error;
        }
    } else if (h < 0.0) {
        log_msg(c, fmi2Error, "negative step size h=%g", h);
        return fmi2Error;
    }
    outputs(s, x_b + (v_b + 0.5 * a_b * h) * h, v_b + a_b * h, F_d);
    return fmi2OK;
}
