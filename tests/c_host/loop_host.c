/*
 * A closed-loop FMI co-simulation host in C (FMI 2.0 or 3.0), for linux64 and win64.
 *
 * It runs the hammer experiment with two FMUs, a plant and a controller, the way the `sampled`
 * algorithm of our master with order [controller, plant] does it: at t_k = k h the controller
 * reads the plant's sensor output and steps [t_k, t_k + h]; its command and the hammer force
 * averaged over the step (as pvi_cosim.signals.Hammer holds it: the exact integral of the
 * half-sine, so the impulse is right) go to the plant, which then steps [t_k, t_k + h]. Compiled with gcc (dlopen) for linux64
 * and with x86_64-w64-mingw32-gcc (LoadLibraryA/GetProcAddress) for win64, where tests run it
 * under wine. tests/toolchain/test_win64.py compares the two runs.
 *
 * Numbers cross the command line and stdout as the 16 hex digits of their IEEE-754 bits, so no
 * C runtime's decimal conversion can change a bit (msvcrt's strtod and printf are not glibc's).
 *
 * usage: loop_host FMI PLANT_DIR PLANT_ID PLANT_GUID CTRL_DIR CTRL_ID CTRL_GUID STEPS H [options]
 *   FMI          2 or 3
 *   -P VR=BITS   plant Float64 parameter, set before initialization (repeatable)
 *   -C VR=BITS   controller Float64 parameter (repeatable)
 *   -B VR=0|1    plant Boolean parameter (repeatable)
 *   -w VR,VR,VR,VR  plant sensor output, controller sensor input, controller command output,
 *                   plant valve input
 *   -F VR        plant force input
 *   -k T0,A,W    hammer blow: F(t) = A sin(pi (t - T0) / W) for T0 <= t < T0 + W (bits, comma separated)
 *   -o VR,...    plant outputs printed after every step
 * Output: one line per communication point: time and the outputs, as hex bits.
 * Exit status: 0 on success, 2 on bad usage, 3 on a load or FMI failure.
 */
#include <inttypes.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2FunctionTypes.h"
#include "fmi3FunctionTypes.h"

#ifdef _WIN32
#include <windows.h>
#define PLATFORM2 "win64"
#define PLATFORM3 "x86_64-windows"
#define LIB_EXT ".dll"
#else
#include <dlfcn.h>
#define PLATFORM2 "linux64"
#define PLATFORM3 "x86_64-linux"
#define LIB_EXT ".so"
#endif

#define PI 3.141592653589793
#define MAX_VARS 32

static void *lib_open(const char *path) {
#ifdef _WIN32
    return (void *)LoadLibraryA(path);
#else
    return dlopen(path, RTLD_NOW | RTLD_LOCAL);
#endif
}

static void *lib_sym(void *lib, const char *name) {
    void *sym = NULL;
#ifdef _WIN32
    FARPROC proc = GetProcAddress((HMODULE)lib, name);
    memcpy(&sym, &proc, sizeof sym); /* a function pointer to void*, without a cast warning */
#else
    sym = dlsym(lib, name);
#endif
    if (!sym) {
        fprintf(stderr, "loop_host: missing symbol %s\n", name);
        exit(3);
    }
    return sym;
}

static double from_bits(const char *text) {
    uint64_t bits = strtoull(text, NULL, 16);
    double x;
    memcpy(&x, &bits, sizeof x);
    return x;
}

static void print_bits(double x, char sep) {
    uint64_t bits;
    memcpy(&bits, &x, sizeof bits);
    printf("%016" PRIx64 "%c", bits, sep);
}

/* One FMU, FMI 2.0 or 3.0, behind the few calls the loop needs. */
typedef struct {
    int fmi;
    void *lib, *inst;
    fmi2SetRealTYPE *setReal2;
    fmi2GetRealTYPE *getReal2;
    fmi2DoStepTYPE *doStep2;
    fmi3SetFloat64TYPE *setFloat64;
    fmi3GetFloat64TYPE *getFloat64;
    fmi3DoStepTYPE *doStep3;
    fmi2SetBooleanTYPE *setBoolean2;
    fmi3SetBooleanTYPE *setBoolean3;
} Fmu;

static void logger2(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status, fmi2String category,
                    fmi2String message, ...) {
    (void)env, (void)category;
    va_list args;
    va_start(args, message);
    fprintf(stderr, "[%s status=%d] ", instance ? instance : "?", (int)status);
    vfprintf(stderr, message, args);
    fputc('\n', stderr);
    va_end(args);
}

static void logger3(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message) {
    (void)env, (void)category;
    fprintf(stderr, "[status=%d] %s\n", (int)status, message);
}

/* Mean of the half-sine blow over [t, t + h]: A/k [cos(k (lo - T0)) - cos(k (hi - T0))] / h, k = pi / W. */
static double blow_average(const double blow[3], double t, double h) {
    double t0 = blow[0], amplitude = blow[1], width = blow[2], k = PI / width;
    double lo = t > t0 ? t : t0, hi = t + h < t0 + width ? t + h : t0 + width;
    if (!(hi > lo)) return 0.0;
    return (amplitude / k) * (cos(k * (lo - t0)) - cos(k * (hi - t0))) / h;
}

static int fail(const char *what, int status) {
    fprintf(stderr, "loop_host: %s returned status %d\n", what, status);
    return 3;
}

#define CHECK(call, what)                          \
    do {                                           \
        int s_ = (int)(call);                      \
        if (s_ > 1) return fail(what, s_);         \
    } while (0)

static int load(Fmu *f, int fmi, const char *dir, const char *id, const char *guid, const char *name) {
    char path[4096];
    snprintf(path, sizeof path, "%s/binaries/%s/%s%s", dir, fmi == 2 ? PLATFORM2 : PLATFORM3, id, LIB_EXT);
    memset(f, 0, sizeof *f);
    f->fmi = fmi;
    f->lib = lib_open(path);
    if (!f->lib) {
        fprintf(stderr, "loop_host: cannot load %s\n", path);
        return 3;
    }
    if (fmi == 2) {
        static fmi2CallbackFunctions callbacks = {logger2, calloc, free, NULL, NULL};
        fmi2InstantiateTYPE *instantiate = (fmi2InstantiateTYPE *)lib_sym(f->lib, "fmi2Instantiate");
        f->setReal2 = (fmi2SetRealTYPE *)lib_sym(f->lib, "fmi2SetReal");
        f->getReal2 = (fmi2GetRealTYPE *)lib_sym(f->lib, "fmi2GetReal");
        f->doStep2 = (fmi2DoStepTYPE *)lib_sym(f->lib, "fmi2DoStep");
        f->setBoolean2 = (fmi2SetBooleanTYPE *)lib_sym(f->lib, "fmi2SetBoolean");
        f->inst = instantiate(name, fmi2CoSimulation, guid, "file:///", &callbacks, fmi2False, fmi2False);
    } else {
        fmi3InstantiateCoSimulationTYPE *instantiate =
            (fmi3InstantiateCoSimulationTYPE *)lib_sym(f->lib, "fmi3InstantiateCoSimulation");
        f->setFloat64 = (fmi3SetFloat64TYPE *)lib_sym(f->lib, "fmi3SetFloat64");
        f->getFloat64 = (fmi3GetFloat64TYPE *)lib_sym(f->lib, "fmi3GetFloat64");
        f->doStep3 = (fmi3DoStepTYPE *)lib_sym(f->lib, "fmi3DoStep");
        f->setBoolean3 = (fmi3SetBooleanTYPE *)lib_sym(f->lib, "fmi3SetBoolean");
        f->inst = instantiate(name, guid, NULL, fmi3False, fmi3False, fmi3False, fmi3False, NULL, 0, NULL, logger3,
                              NULL);
    }
    if (!f->inst) {
        fprintf(stderr, "loop_host: instantiating %s returned NULL\n", id);
        return 3;
    }
    return 0;
}

static int set_reals(Fmu *f, const unsigned *vr, size_t n, const double *v) {
    if (f->fmi == 2) return (int)f->setReal2(f->inst, vr, n, v);
    return (int)f->setFloat64(f->inst, vr, n, v, n);
}

static int get_reals(Fmu *f, const unsigned *vr, size_t n, double *v) {
    if (f->fmi == 2) return (int)f->getReal2(f->inst, vr, n, v);
    return (int)f->getFloat64(f->inst, vr, n, v, n);
}

static int set_bools(Fmu *f, const unsigned *vr, size_t n, const int *v) {
    if (f->fmi == 2) return (int)f->setBoolean2(f->inst, vr, n, v);
    fmi3Boolean b[MAX_VARS];
    for (size_t k = 0; k < n; k++) b[k] = v[k] ? fmi3True : fmi3False;
    return (int)f->setBoolean3(f->inst, vr, n, b, n);
}

static int do_step(Fmu *f, double t, double h) {
    if (f->fmi == 2) return (int)f->doStep2(f->inst, t, h, fmi2True);
    fmi3Boolean event = fmi3False, terminate = fmi3False, early = fmi3False;
    double last = t;
    return (int)f->doStep3(f->inst, t, h, fmi3True, &event, &terminate, &early, &last);
}

static int initialize(Fmu *f, const unsigned *pvr, const double *pval, size_t np, const unsigned *bvr,
                      const int *bval, size_t nb) {
    if (f->fmi == 2) {
        CHECK(((fmi2SetupExperimentTYPE *)lib_sym(f->lib, "fmi2SetupExperiment"))(f->inst, fmi2False, 0.0, 0.0,
                                                                                 fmi2False, 0.0),
              "fmi2SetupExperiment");
        if (np) CHECK(set_reals(f, pvr, np, pval), "setting parameters");
        if (nb) CHECK(set_bools(f, bvr, nb, bval), "setting Boolean parameters");
        CHECK(((fmi2EnterInitializationModeTYPE *)lib_sym(f->lib, "fmi2EnterInitializationMode"))(f->inst),
              "fmi2EnterInitializationMode");
        CHECK(((fmi2ExitInitializationModeTYPE *)lib_sym(f->lib, "fmi2ExitInitializationMode"))(f->inst),
              "fmi2ExitInitializationMode");
    } else {
        if (np) CHECK(set_reals(f, pvr, np, pval), "setting parameters");
        if (nb) CHECK(set_bools(f, bvr, nb, bval), "setting Boolean parameters");
        CHECK(((fmi3EnterInitializationModeTYPE *)lib_sym(f->lib, "fmi3EnterInitializationMode"))(
                  f->inst, fmi3False, 0.0, 0.0, fmi3False, 0.0),
              "fmi3EnterInitializationMode");
        CHECK(((fmi3ExitInitializationModeTYPE *)lib_sym(f->lib, "fmi3ExitInitializationMode"))(f->inst),
              "fmi3ExitInitializationMode");
    }
    return 0;
}

static void finish(Fmu *f) {
    if (f->fmi == 2) {
        ((fmi2TerminateTYPE *)lib_sym(f->lib, "fmi2Terminate"))(f->inst);
        ((fmi2FreeInstanceTYPE *)lib_sym(f->lib, "fmi2FreeInstance"))(f->inst);
    } else {
        ((fmi3TerminateTYPE *)lib_sym(f->lib, "fmi3Terminate"))(f->inst);
        ((fmi3FreeInstanceTYPE *)lib_sym(f->lib, "fmi3FreeInstance"))(f->inst);
    }
}

static int parse_list(const char *text, unsigned *out, int max) {
    int n = 0;
    const char *p = text;
    while (n < max && *p) {
        char *end;
        out[n++] = (unsigned)strtoul(p, &end, 10);
        if (*end != ',') break;
        p = end + 1;
    }
    return n;
}

static int parse_param(const char *arg, unsigned *vr, double *value) {
    const char *eq = strchr(arg, '=');
    if (!eq) return 0;
    *vr = (unsigned)strtoul(arg, NULL, 10);
    *value = from_bits(eq + 1);
    return 1;
}

int main(int argc, char **argv) {
    if (argc < 10) {
        fprintf(stderr, "usage: %s FMI PLANT_DIR PLANT_ID PLANT_GUID CTRL_DIR CTRL_ID CTRL_GUID STEPS H [options]\n",
                argv[0]);
        return 2;
    }
    int fmi = atoi(argv[1]);
    long steps = strtol(argv[8], NULL, 10);
    double h = from_bits(argv[9]);
    unsigned bvr[MAX_VARS];
    int bval[MAX_VARS], nb = 0;
    unsigned ppvr[MAX_VARS], cpvr[MAX_VARS], wires[4] = {0}, force_vr = 0, ovr[MAX_VARS];
    double ppval[MAX_VARS], cpval[MAX_VARS], oval[MAX_VARS], blow[3] = {0.0, 0.0, 1.0};
    int npp = 0, ncp = 0, nw = 0, no = 0, has_force = 0;
    for (int a = 10; a + 1 < argc; a += 2) {
        const char *opt = argv[a], *arg = argv[a + 1];
        if (!strcmp(opt, "-P") && npp < MAX_VARS && parse_param(arg, &ppvr[npp], &ppval[npp])) npp++;
        else if (!strcmp(opt, "-C") && ncp < MAX_VARS && parse_param(arg, &cpvr[ncp], &cpval[ncp])) ncp++;
        else if (!strcmp(opt, "-B") && nb < MAX_VARS && strchr(arg, '=')) {
            bvr[nb] = (unsigned)strtoul(arg, NULL, 10);
            bval[nb++] = atoi(strchr(arg, '=') + 1);
        } else if (!strcmp(opt, "-w")) nw = parse_list(arg, wires, 4);
        else if (!strcmp(opt, "-F")) force_vr = (unsigned)strtoul(arg, NULL, 10), has_force = 1;
        else if (!strcmp(opt, "-o")) no = parse_list(arg, ovr, MAX_VARS);
        else if (!strcmp(opt, "-k")) {
            char copy[256];
            snprintf(copy, sizeof copy, "%s", arg);
            char *p = copy;
            for (int j = 0; j < 3 && p; j++) {
                char *comma = strchr(p, ',');
                if (comma) *comma = '\0';
                blow[j] = from_bits(p);
                p = comma ? comma + 1 : NULL;
            }
        } else {
            fprintf(stderr, "loop_host: bad option %s %s\n", opt, arg);
            return 2;
        }
    }
    if ((fmi != 2 && fmi != 3) || nw != 4 || !has_force || steps < 1) {
        fprintf(stderr, "loop_host: need FMI 2 or 3, -w with four value references, -F and STEPS >= 1\n");
        return 2;
    }
    Fmu plant, ctrl;
    int rc = load(&plant, fmi, argv[2], argv[3], argv[4], "plant");
    if (!rc) rc = load(&ctrl, fmi, argv[5], argv[6], argv[7], "controller");
    if (!rc) rc = initialize(&plant, ppvr, ppval, (size_t)npp, bvr, bval, (size_t)nb);
    if (!rc) rc = initialize(&ctrl, cpvr, cpval, (size_t)ncp, NULL, NULL, 0);
    if (rc) return rc;

    double sensor, command;
    for (long k = 0; k <= steps; k++) {
        double t = (double)k * h;
        if (no) CHECK(get_reals(&plant, ovr, (size_t)no, oval), "reading the plant's outputs");
        print_bits(t, no ? ',' : '\n');
        for (int j = 0; j < no; j++) print_bits(oval[j], j + 1 < no ? ',' : '\n');
        if (k == steps) break;
        CHECK(get_reals(&plant, &wires[0], 1, &sensor), "reading the sensor");
        CHECK(set_reals(&ctrl, &wires[1], 1, &sensor), "setting the controller's input");
        CHECK(do_step(&ctrl, t, h), "the controller's doStep");
        CHECK(get_reals(&ctrl, &wires[2], 1, &command), "reading the command");
        double force = blow_average(blow, t, h);
        CHECK(set_reals(&plant, &wires[3], 1, &command), "setting the valve");
        CHECK(set_reals(&plant, &force_vr, 1, &force), "setting the force");
        CHECK(do_step(&plant, t, h), "the plant's doStep");
    }
    finish(&ctrl);
    finish(&plant);
    fflush(stdout);
    return 0;
}
