/*
 * NativePviPlant: the PviPlant physics in C, FMI 2.0 or 3.0 co-simulation, no Python.
 *
 * A port of fmus/pvi_plant/pvi_plant_model.py, all of it: the linear chamber of eq. (2) or the
 * polytropic chamber with varying volume, the Dahl hysteresis of the diaphragm, RK4 with substeps
 * and the exact discretization of the linear model. The matrix exponential, the RK4 stages, the
 * output equations, the ADC quantization and the noise generator (CPython's MT19937 seeding,
 * random() and random.gauss) follow the Python code operation by operation, so the two agree to
 * rounding (compiled with -ffp-contract=off). See docs/native.md.
 *
 * Model exchange (docs/model-exchange.md): the same equations as the RK4 step's `deriv`, integrated by
 * the importer, with the sensor chain sampled at time events every T_sample (co-simulation samples it
 * at every doStep). Both interfaces live in this one file and FMU.
 *
 * The generated header NativePviPlant_vars.h (pvi_cosim/toolchain/native_models.py) defines the variables, the GUID
 * or instantiation token, and which FMI API header (FMI_COMMON) wraps the model.
 */
#include "NativePviPlant_vars.h"

#include <math.h>
#include <stdint.h>

#define MT_N 624
#define MT_M 397

typedef struct {
    STATE_VARIABLES;
    /* coefficients derived from the parameters (configure) */
    double m, Ap, Vt, P0, RT, n, kd, cd, Fc, sigma, tau, K, vlim, sens, noise, range, lsb, Bp, Cq, m_gas0;
    double max_substep;
    int bits, nonlinear, hyst, method, orifice;
    double code_max, code_min;
    /* sensor chain: total sensor noise rms, converter noise, gain, high-pass and mode (rad/s) */
    double adc_noise, gain, hp_w, mode_w, mode_z;
    /* orifice valve: supply, exhaust, critical ratio, normalisation */
    double Ps, Pe, b_crit, g0;
    /* the chain's filter states (PlantModel.chain) and its coefficients for the last step size */
    int have_chain;
    double chain[4];
    int have_coef;
    double coef_h, mode_c[5], hp_c[2];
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
    /* model exchange: the start time, samples taken since it and the next sample instant (a time event) */
    double me_t0, me_next;
    long me_k;
} State;

#include FMI_COMMON

/* integrator codes of pvi_plant_model (AUTO, RK4, EXACT) */
enum { AUTO, RK4, EXACT };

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

/* pvi_plant_model.validate, in the same order, with the native names; writes a message, returns 0 if bad. */
static int validate(const State *s, char *msg, size_t size) {
    static const int positive[] = {R_mass, R_A_eff, R_V_0, R_p_0, R_R_air, R_T_air, R_kappa, R_tau_valve,
                                   R_dt_max, R_adc_range, R_f_noise_bw, R_gain_cond, R_p_supply, R_p_exhaust,
                                   R_b_crit, R_zeta_table_mode, R_T_sample};
    static const int nonneg[] = {R_k_membrane, R_c_membrane, R_F_hyst, R_k_hyst, R_u_valve_max, R_acc_noise_rms,
                                 R_acc_noise_density, R_f_hp_sensor, R_adc_noise_V, R_f_table_mode};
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
    int law = s->i[I_valve_law];
    if (law != 0 && law != 1)
        PROBLEM("valve_law=%d must be 0 (flow-control, q = K V) or 1 (orifice)", law);
    if (used == 0 && !(0.0 < s->r[R_b_crit] && s->r[R_b_crit] < 1.0))
        PROBLEM("b_crit=%.17g must be in (0, 1)", s->r[R_b_crit]);
    if (used == 0 && law == 1 && !(s->r[R_p_exhaust] < s->r[R_p_0] && s->r[R_p_0] < s->r[R_p_supply]))
        PROBLEM("the orifice valve needs p_exhaust < p_0 < p_supply");
    int solver = s->i[I_solver];
    if (solver != AUTO && solver != RK4 && solver != EXACT)
        PROBLEM("solver=%d must be 0 (auto), 1 (RK4) or 2 (exact)", solver);
    else if (solver == EXACT && (s->b[B_polytropic_chamber] || s->r[R_F_hyst] != 0 || law))
        PROBLEM("solver=2 (exact discretization) needs a linear model: set polytropic_chamber=false, "
                "F_hyst=0 and valve_law=0, or use solver=0 (auto) / 1 (RK4)");
    if (used == 0 && s->b[B_polytropic_chamber] && s->r[R_V_0] + s->r[R_A_eff] * s->r[R_z_payload_0] <= 0)
        PROBLEM("z_payload_0 collapses the chamber volume (V_0 + A_eff*z_payload_0 <= 0)");
#undef PROBLEM
    return used == 0;
}

/* PlantModel.orifice_psi: P_up phi(P_down / P_up), choked below b_crit, elliptic above, 0 without a drop. */
static double orifice_psi(const State *s, double p_up, double p_down) {
    if (p_up <= p_down) return 0.0;
    double r = p_down / p_up, b = s->b_crit;
    return r <= b ? p_up : p_up * sqrt(1.0 - pow((r - b) / (1.0 - b), 2.0));
}

/* PlantModel.orifice_flow: the steady valve mass flow at command Vc and chamber pressure P. */
static double orifice_flow(const State *s, double Vc, double P) {
    if (Vc >= 0.0) return s->K * Vc * orifice_psi(s, s->Ps, P) / s->g0;
    return -s->K * -Vc * orifice_psi(s, P, s->Pe) / s->g0;
}

static void configure(State *s) {
    const double *r = s->r;
    s->m = r[R_mass];
    s->Ap = r[R_A_eff];
    s->Vt = r[R_V_0];
    s->P0 = r[R_p_0];
    s->RT = r[R_R_air] * r[R_T_air];
    s->n = r[R_kappa];
    s->nonlinear = s->b[B_polytropic_chamber];
    s->kd = r[R_k_membrane];
    s->cd = r[R_c_membrane];
    s->Fc = r[R_F_hyst];
    s->sigma = r[R_k_hyst];
    s->tau = r[R_tau_valve];
    s->K = r[R_K_valve];
    s->vlim = r[R_u_valve_max];
    s->sens = r[R_acc_sens];
    /* the PSD over the bandwidth plus the plain rms: independent, so the variances add (Python's x ** 2 is pow) */
    s->noise = sqrt(pow(r[R_acc_noise_rms], 2.0) + r[R_acc_noise_density] * r[R_f_noise_bw]);
    s->adc_noise = r[R_adc_noise_V];
    s->gain = r[R_gain_cond];
    s->hp_w = 2.0 * PI * r[R_f_hp_sensor];
    s->mode_w = 2.0 * PI * r[R_f_table_mode];
    s->mode_z = r[R_zeta_table_mode];
    s->orifice = s->i[I_valve_law] == 1;
    s->bits = s->i[I_adc_bits];
    s->range = r[R_adc_range];
    s->max_substep = r[R_dt_max];
    if (s->orifice) {
        s->Ps = r[R_p_supply];
        s->Pe = r[R_p_exhaust];
        s->b_crit = r[R_b_crit];
        /* the mean of the filling and venting gains at p_0 is K_valve, as PlantModel.configure */
        s->g0 = 0.5 * (orifice_psi(s, s->Ps, s->P0) + orifice_psi(s, s->P0, s->Pe));
    }
    s->hyst = s->Fc > 0.0;
    s->Bp = s->n * s->Ap * s->P0 / s->Vt;
    s->Cq = s->n * s->RT / s->Vt;
    s->m_gas0 = s->P0 * s->Vt / s->RT;
    s->method = s->i[I_solver];
    if (s->method == AUTO) s->method = (s->nonlinear || s->hyst || s->orifice) ? RK4 : EXACT;
    if (s->bits > 0) {
        s->lsb = 2.0 * s->range / ldexp(1.0, s->bits);
        s->code_max = ldexp(1.0, s->bits - 1) - 1.0;
        s->code_min = -ldexp(1.0, s->bits - 1);
    } else {
        s->lsb = 0.0;
    }
    s->have_phi = 0;
    s->have_coef = 0;
    s->dirty = 0;
}

/* PlantModel._chain_coefficients: the table-top mode (Tustin prewarped at its frequency) and the IEPE
 * high-pass (Tustin) for step h; kept for the last step size. */
static void chain_coefficients(State *s, double h) {
    if (s->have_coef && s->coef_h == h) return;
    double w = s->mode_w, z = s->mode_z;
    if (w > 0.0) {
        double K = w / tan(0.5 * w * h);
        double a0 = K * K + 2.0 * z * w * K + w * w;
        s->mode_c[0] = (2.0 * z * w * K + w * w) / a0;
        s->mode_c[1] = 2.0 * w * w / a0;
        s->mode_c[2] = (w * w - 2.0 * z * w * K) / a0;
        s->mode_c[3] = (2.0 * w * w - 2.0 * K * K) / a0;
        s->mode_c[4] = (K * K - 2.0 * z * w * K + w * w) / a0;
    }
    double cc = 2.0 / h;
    if (s->hp_w > 0.0) {
        s->hp_c[0] = cc / (cc + s->hp_w);
        s->hp_c[1] = (cc - s->hp_w) / (cc + s->hp_w);
    }
    s->coef_h = h;
    s->have_coef = 1;
}

/* PlantModel._sensor: table-top mode, sensitivity, sensor noise, IEPE high-pass, conditioning gain,
 * converter noise, clipping and quantization, referred back to the sensor's output. The noise draws
 * come in the Python order (sensor, then converter), so the generator's sequence is the same. */
static double sensor(State *s, double a, double h) {
    double u;
    if (h > 0.0 && s->have_chain) {
        double *st = s->chain;
        chain_coefficients(s, h);
        if (s->mode_w > 0.0) {
            const double *c = s->mode_c;
            double y = c[0] * a + st[0];
            st[0] = c[1] * a - c[3] * y + st[1];
            st[1] = c[2] * a - c[4] * y;
            a = y;
        }
        u = s->sens * a;
        if (s->noise > 0.0) u += gauss(s, 0.0, s->noise);
        if (s->hp_w > 0.0) {
            double y = s->hp_c[0] * (u - st[2]) + s->hp_c[1] * st[3];
            st[2] = u, st[3] = y;
            u = y;
        }
    } else {
        /* first output (reset): the filters start in steady state with this input */
        u = s->sens * a;
        if (s->noise > 0.0) u += gauss(s, 0.0, s->noise);
        s->have_chain = 1;
        s->chain[0] = s->chain[1] = 0.0;
        s->chain[2] = s->chain[3] = u;
        if (s->mode_w > 0.0) {
            /* direct form II transposed at rest with input a (DC gain 1); Python takes the 1 ms coefficients */
            chain_coefficients(s, 1e-3);
            s->chain[0] = (1.0 - s->mode_c[0]) * a;
            s->chain[1] = (s->mode_c[2] - s->mode_c[4]) * a;
        }
    }
    double y = s->gain * u;
    if (s->adc_noise > 0.0) y += gauss(s, 0.0, s->adc_noise);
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
    return y / s->gain;
}

/* The outputs of the states except the sensor's; returns the payload acceleration. */
static double continuous_outputs(State *s, double x_b, double v_b, double F_d) {
    double F_dia = -s->kd * (s->x - x_b) - s->cd * (s->v - v_b) + s->Fh;
    double a = (s->Ap * s->p + F_d + F_dia) / s->m;
    s->r[R_F_membrane] = F_dia;
    s->r[R_z_rel] = s->x - x_b;
    s->r[R_acc_payload] = a;
    s->r[R_vel_payload] = s->v;
    s->r[R_z_payload] = s->x;
    s->r[R_p_chamber] = s->P0 + s->p;
    s->r[R_mdot_in] = s->q;
    s->r[R_m_air] = s->m_gas0 + s->dm;
    return a;
}

static void outputs(State *s, double x_b, double v_b, double F_d, double h) {
    double a = continuous_outputs(s, x_b, v_b, F_d);
    s->r[R_acc_meas_V] = sensor(s, a, h);
}

/* PlantModel.reset: returns 0 (message in msg) if the polytropic chamber starts collapsed. */
static int reset(State *s, char *msg, size_t size) {
    mt_seed(s, s->i[I_noise_seed]);
    double x0 = s->r[R_z_payload_0], x_b = s->r[R_z_base];
    s->x = x0;
    s->v = 0.0;
    if (s->nonlinear) {
        double V = s->Vt + s->Ap * (x0 - x_b);
        if (V <= 0) {
            snprintf(msg, size, "initial chamber volume %.17g m3 <= 0 (z_payload_0=%.17g, z_base=%.17g)", V, x0, x_b);
            return 0;
        }
        s->p = s->P0 * pow(s->Vt / V, s->n) - s->P0;
    } else {
        s->p = -s->Bp * (x0 - x_b);
    }
    s->q = 0.0;
    s->dm = 0.0;
    s->Fh = 0.0;
    s->have_chain = 0; /* set from the first output */
    outputs(s, x_b, s->r[R_dz_base], s->r[R_F_dist], 0.0);
    return 1;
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

/* The exact step: [x, v, p, q, dm]' = rows of exp(M h) . u, summed left to right as in Python. */
static void step_exact(State *s, double h, double Vc, double F_d, double x_b, double v_b, double a_b) {
    transition(s, h);
    double u[NA] = {s->x, s->v, s->p, s->q, s->dm, Vc, F_d, x_b, v_b, a_b};
    double next[5];
    for (int i = 0; i < 5; i++) {
        double sum = 0.0;
        for (int j = 0; j < NA; j++) sum += s->phi[i][j] * u[j];
        next[i] = sum;
    }
    s->x = next[0], s->v = next[1], s->p = next[2], s->q = next[3], s->dm = next[4];
}

/* The inputs of one RK4 step: held valve command and force, base on a parabola from s = 0. */
typedef struct {
    double Kq, itau, F_d, x_b0, v_b0, a_b, Vc;
} Drive;

/* The `deriv` closure of PlantModel._step_rk4, same expressions in the same order. Returns 0 and
 * writes a message if the polytropic chamber's volume collapsed. */
static int deriv(const State *s, const Drive *d, const double y[5], double t_sub, double out[4], char *msg,
                 size_t size) {
    double x = y[0], v = y[1], p = y[2], q = y[3], Fh = y[4];
    double vb = d->v_b0 + d->a_b * t_sub;
    double xb = d->x_b0 + (d->v_b0 + 0.5 * d->a_b * t_sub) * t_sub;
    double vr = v - vb;
    double a = (s->Ap * p + d->F_d - s->kd * (x - xb) - s->cd * vr + Fh) / s->m;
    double dp;
    if (s->nonlinear) {
        double V = s->Vt + s->Ap * (x - xb);
        if (V <= 0.0) {
            snprintf(msg, size, "chamber volume collapsed: V=%.17g m3 (z_payload - z_base = %.17g m)", V, x - xb);
            return 0;
        }
        dp = s->n / V * (s->RT * q - (s->P0 + p) * s->Ap * vr);
    } else {
        dp = s->Cq * q - s->Bp * vr;
    }
    out[0] = a;
    out[1] = dp;
    out[2] = ((s->orifice ? orifice_flow(s, d->Vc, s->P0 + p) : d->Kq) - q) * d->itau;
    out[3] = s->hyst ? s->sigma * (-vr - fabs(vr) * Fh / s->Fc) : 0.0;
    return 1;
}

/* PlantModel._step_rk4: classical RK4 over ceil(h / dt_max) equal substeps. */
static int step_rk4(State *s, double h, double Vc, const Drive *base, char *msg, size_t size) {
    double n_sub = ceil(h / s->max_substep * (1.0 - 1e-12));
    long nsub = n_sub < 1.0 ? 1 : (long)n_sub;
    double dt = h / (double)nsub;
    Drive d = *base;
    d.Kq = s->K * Vc;
    d.Vc = Vc;
    d.itau = 1.0 / s->tau;
    double x = s->x, v = s->v, p = s->p, q = s->q, dm = s->dm, Fh = s->Fh;
    double half = 0.5 * dt;
    double k1[4], k2[4], k3[4], k4[4];
    for (long k = 0; k < nsub; k++) {
        double t_sub = (double)k * dt;
        double y1[5] = {x, v, p, q, Fh};
        if (!deriv(s, &d, y1, t_sub, k1, msg, size)) return 0;
        double x2 = x + half * v, v2 = v + half * k1[0], pp2 = p + half * k1[1], qq2 = q + half * k1[2];
        double F2 = Fh + half * k1[3];
        double y2[5] = {x2, v2, pp2, qq2, F2};
        if (!deriv(s, &d, y2, t_sub + half, k2, msg, size)) return 0;
        double x3 = x + half * v2, v3 = v + half * k2[0], pp3 = p + half * k2[1], qq3 = q + half * k2[2];
        double F3 = Fh + half * k2[3];
        double y3[5] = {x3, v3, pp3, qq3, F3};
        if (!deriv(s, &d, y3, t_sub + half, k3, msg, size)) return 0;
        double x4 = x + dt * v3, v4 = v + dt * k3[0], pp4 = p + dt * k3[1], qq4 = q + dt * k3[2];
        double F4 = Fh + dt * k3[3];
        double y4[5] = {x4, v4, pp4, qq4, F4};
        if (!deriv(s, &d, y4, t_sub + dt, k4, msg, size)) return 0;
        double w = dt / 6.0;
        x += w * (v + 2.0 * (v2 + v3) + v4);
        v += w * (k1[0] + 2.0 * (k2[0] + k3[0]) + k4[0]);
        p += w * (k1[1] + 2.0 * (k2[1] + k3[1]) + k4[1]);
        dm += w * (q + 2.0 * (qq2 + qq3) + qq4);
        q += w * (k1[2] + 2.0 * (k2[2] + k3[2]) + k4[2]);
        Fh += w * (k1[3] + 2.0 * (k2[3] + k3[3]) + k4[3]);
    }
    s->x = x, s->v = v, s->p = p, s->q = q, s->dm = dm, s->Fh = Fh;
    return 1;
}

static void model_defaults(State *s) {
    char msg[300];
    memset(s, 0, sizeof *s);
    memcpy(s->r, START_REAL, sizeof s->r);
    memcpy(s->i, START_INT, sizeof s->i);
    memcpy(s->b, START_BOOL, sizeof s->b);
    configure(s);
    (void)reset(s, msg, sizeof msg); /* the defaults are linear: cannot fail */
}

static int fail(Instance *c, const char *what, const char *msg) {
    c->s.failed = 1;
    log_msg(c, ST_ERROR, "%s%s", what, msg);
    return ST_ERROR;
}

static int model_exit_init(Instance *c) {
    State *s = &c->s;
    char msg[800];
    if (!validate(s, msg, sizeof msg)) return fail(c, "invalid " MODEL_NAME " parameters: ", msg);
    configure(s);
    if (!reset(s, msg, sizeof msg)) return fail(c, "", msg);
    s->failed = 0;
    return ST_OK;
}

static int model_do_step(Instance *c, double t, double h) {
    State *s = &c->s;
    char msg[800];
    if (s->dirty) {
        if (!validate(s, msg, sizeof msg)) return fail(c, "invalid " MODEL_NAME " parameters: ", msg);
        configure(s);
    }
    if (s->failed) {
        log_msg(c, ST_ERROR, "cannot step: the plant failed before");
        return ST_ERROR;
    }
    double V_valve = s->r[R_u_valve_V], x_b = s->r[R_z_base], v_b = s->r[R_dz_base], a_b = s->r[R_ddz_base];
    double F_d = s->r[R_F_dist];
    if (h > 0.0) {
        double lim = s->vlim;
        double Vc = V_valve > lim ? lim : (V_valve < -lim ? -lim : V_valve);
        if (s->method == EXACT) {
            step_exact(s, h, Vc, F_d, x_b, v_b, a_b);
        } else {
            Drive d = {0.0, 0.0, F_d, x_b, v_b, a_b, Vc};
            if (!step_rk4(s, h, Vc, &d, msg, sizeof msg)) return fail(c, "", msg);
        }
        if (!isfinite(s->x + s->v + s->p + s->q + s->dm + s->Fh)) {
            snprintf(msg, sizeof msg, "non-finite plant state at t=%.9g s: z_payload=%g, vel_payload=%g, p-p_0=%g, "
                     "mdot_in=%g, F_hyst state=%g", t + h, s->x, s->v, s->p, s->q, s->Fh);
            return fail(c, "", msg);
        }
    } else if (h < 0.0) {
        log_msg(c, ST_ERROR, "negative step size h=%g", h);
        return ST_ERROR;
    }
    outputs(s, x_b + (v_b + 0.5 * a_b * h) * h, v_b + a_b * h, F_d, h);
    return ST_OK;
}

/* ---- model exchange ---- */

static int reconfigure(Instance *c) {
    State *s = &c->s;
    char msg[800];
    if (!s->dirty) return ST_OK;
    if (!validate(s, msg, sizeof msg)) return fail(c, "invalid " MODEL_NAME " parameters: ", msg);
    configure(s);
    return ST_OK;
}

static int model_me_init(Instance *c, double start) {
    State *s = &c->s;
    s->me_t0 = start;
    s->me_k = 0;
    s->me_next = start + s->r[R_T_sample];
    return ST_OK;
}

static void model_me_get_x(Instance *c, double x[ME_NX]) {
    const State *s = &c->s;
    x[0] = s->x, x[1] = s->v, x[2] = s->p, x[3] = s->q, x[4] = s->dm, x[5] = s->Fh;
}

static void model_me_set_x(Instance *c, const double x[ME_NX]) {
    State *s = &c->s;
    s->x = x[0], s->v = x[1], s->p = x[2], s->q = x[3], s->dm = x[4], s->Fh = x[5];
}

/* Typical magnitudes of the states in the hammer and levelling runs (CVode's absolute tolerance is
 * rtol times these). */
static void model_me_nominals(double n[ME_NX]) {
    n[0] = 1e-3, n[1] = 1e-2, n[2] = 1e3, n[3] = 1e-5, n[4] = 1e-6, n[5] = 1.0;
}

/* d/dt [x, v, p, q, dm, Fh] with the inputs as they are: `deriv` of the RK4 step with the base held
 * at its input values (a co-simulation step moves it on a parabola from ddz_base instead). */
static int model_me_derivatives(Instance *c, double dx[ME_NX]) {
    State *s = &c->s;
    char msg[300];
    int st = reconfigure(c);
    if (st != ST_OK) return st;
    double V_valve = s->r[R_u_valve_V], lim = s->vlim;
    double Vc = V_valve > lim ? lim : (V_valve < -lim ? -lim : V_valve);
    Drive d = {s->K * Vc, 1.0 / s->tau, s->r[R_F_dist], s->r[R_z_base], s->r[R_dz_base], 0.0, Vc};
    double y[5] = {s->x, s->v, s->p, s->q, s->Fh}, out[4];
    if (!deriv(s, &d, y, 0.0, out, msg, sizeof msg)) return fail(c, "", msg);
    dx[0] = s->v, dx[1] = out[0], dx[2] = out[1], dx[3] = out[2], dx[4] = s->q, dx[5] = out[3];
    return ST_OK;
}

/* The outputs at the current time, states and inputs (all but the sampled acc_meas_V), the states and
 * their derivatives as variables. */
static int model_me_outputs(Instance *c) {
    State *s = &c->s;
    double dx[ME_NX];
    int st = model_me_derivatives(c, dx);
    if (st != ST_OK) return st;
    continuous_outputs(s, s->r[R_z_base], s->r[R_dz_base], s->r[R_F_dist]);
    s->r[R_x_s] = s->x, s->r[R_v_s] = s->v, s->r[R_p_s] = s->p;
    s->r[R_q_s] = s->q, s->r[R_dm_s] = s->dm, s->r[R_Fh_s] = s->Fh;
    s->r[R_der_x_s] = dx[0], s->r[R_der_v_s] = dx[1], s->r[R_der_p_s] = dx[2];
    s->r[R_der_q_s] = dx[3], s->r[R_der_dm_s] = dx[4], s->r[R_der_Fh_s] = dx[5];
    return ST_OK;
}

/* An event at `time`: at a sample instant the sensor chain and ADC take the payload acceleration, as a
 * co-simulation doStep ending there does (same draws of the noise generator, in the same order). */
static int model_me_event(Instance *c, double time, int *next_defined, double *next_time) {
    State *s = &c->s;
    int st = reconfigure(c);
    if (st != ST_OK) return st;
    if (s->failed) {
        log_msg(c, ST_ERROR, "cannot continue: the plant failed before");
        return ST_ERROR;
    }
    if (time >= s->me_next) {
        double a = continuous_outputs(s, s->r[R_z_base], s->r[R_dz_base], s->r[R_F_dist]);
        s->r[R_acc_meas_V] = sensor(s, a, s->r[R_T_sample]);
        s->me_k += 1;
        s->me_next = s->me_t0 + (double)(s->me_k + 1) * s->r[R_T_sample];
    }
    *next_defined = 1;
    *next_time = s->me_next;
    return ST_OK;
}
