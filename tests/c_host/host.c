/*
 * A minimal FMI 2.0 co-simulation host in C, for tests/toolchain/test_c_host.py.
 *
 * It has no Python of its own: it dlopen()s the FMU's binaries/linux64/<id>.so with RTLD_LOCAL (as
 * FMIL-based tools, the FMU Compliance Checker and OMSimulator do; compiled with mingw-w64 for win64 it
 * loads binaries/win64/<id>.dll with LoadLibraryA, for wine) and runs the full calling
 * sequence: instantiate, setupExperiment, set parameters, enter/exit initialization, then for each
 * of N steps set inputs, doStep, get outputs; finally terminate and freeInstance.
 *
 * usage: host FMU_DIR MODEL_ID GUID STEPS STEP_SIZE [options]
 *   -p VR=VALUE   set a Real before initialization (repeatable)
 *   -i VR,VR,...  Real inputs, set before every doStep
 *   -c VALUE,...  constant values for the -i inputs
 *   -f FILE       input values for the -i inputs, one line per step (comma or space separated)
 *   -o VR,VR,...  Real outputs, printed after initialization and after every step
 *   -s 1          also set the first inputs in initialization mode (the values at the start time)
 * Output: CSV on stdout, "time,<vr>,..." header, then one row per communication point, %.17g.
 * Exit status: 0 on success, 2 on bad usage, 3 on a load or FMI failure.
 */
#ifdef _WIN32
#include <windows.h>
#define dlopen(path, flags) ((void *)LoadLibraryA(path))
#define dlsym(lib, name) ((void *)GetProcAddress((HMODULE)(lib), name))
#define dlclose(lib) FreeLibrary((HMODULE)(lib))
#define dlerror() "LoadLibraryA failed"
#define strtok_r strtok_s
#define PLATFORM "win64"
#define LIB_EXT ".dll"
#define URI_ROOT "file:///"
#else
#define _POSIX_C_SOURCE 200809L
#include <dlfcn.h>
#define PLATFORM "linux64"
#define LIB_EXT ".so"
#define URI_ROOT "file://"
#endif
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#define MAX_VARS 64

static void logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status, fmi2String category,
                   fmi2String message, ...) {
    (void)env;
    va_list args;
    va_start(args, message);
    fprintf(stderr, "[fmu %s status=%d %s] ", instance ? instance : "?", (int)status, category ? category : "");
    vfprintf(stderr, message, args);
    fputc('\n', stderr);
    va_end(args);
}

static int parse_vrs(const char *text, fmi2ValueReference *out) {
    int n = 0;
    char *copy = strdup(text), *save = NULL;
    for (char *tok = strtok_r(copy, ",", &save); tok; tok = strtok_r(NULL, ",", &save)) {
        if (n == MAX_VARS) break;
        out[n++] = (fmi2ValueReference)strtoul(tok, NULL, 10);
    }
    free(copy);
    return n;
}

static int parse_reals(char *text, fmi2Real *out, int max) {
    int n = 0;
    char *p = text, *end;
    while (n < max) {
        while (*p == ',' || *p == ' ' || *p == '\t') p++;
        double v = strtod(p, &end);
        if (end == p) break;
        out[n++] = v;
        p = end;
    }
    return n;
}

static void *need(void *lib, const char *name) {
    void *sym = dlsym(lib, name);
    if (!sym) {
        fprintf(stderr, "host: missing symbol %s: %s\n", name, dlerror());
        exit(3);
    }
    return sym;
}

#define CHECK(call)                                                              \
    do {                                                                         \
        fmi2Status s_ = (call);                                                  \
        if (s_ > fmi2Warning) {                                                  \
            fprintf(stderr, "host: %s returned status %d\n", #call, (int)s_);    \
            return 3;                                                            \
        }                                                                        \
    } while (0)

int main(int argc, char **argv) {
    if (argc < 6) {
        fprintf(stderr, "usage: %s FMU_DIR MODEL_ID GUID STEPS STEP_SIZE [-p VR=V] [-i VRS] [-c VALS] [-f FILE] [-o VRS]\n",
                argv[0]);
        return 2;
    }
    const char *dir = argv[1], *model = argv[2], *guid = argv[3];
    long steps = strtol(argv[4], NULL, 10);
    double h = strtod(argv[5], NULL);
    fmi2ValueReference pvr[MAX_VARS], ivr[MAX_VARS], ovr[MAX_VARS];
    fmi2Real pval[MAX_VARS], ival[MAX_VARS], oval[MAX_VARS];
    int np = 0, ni = 0, no = 0, nc = 0, start_inputs = 0;
    FILE *infile = NULL;
    for (int a = 6; a < argc; a++) {
        if (a + 1 >= argc) return 2;
        const char *opt = argv[a], *arg = argv[++a];
        if (!strcmp(opt, "-p") && np < MAX_VARS) {
            char *eq = strchr(arg, '=');
            if (!eq) return 2;
            pvr[np] = (fmi2ValueReference)strtoul(arg, NULL, 10);
            pval[np++] = strtod(eq + 1, NULL);
        } else if (!strcmp(opt, "-i")) {
            ni = parse_vrs(arg, ivr);
        } else if (!strcmp(opt, "-c")) {
            char *copy = strdup(arg);
            nc = parse_reals(copy, ival, MAX_VARS);
            free(copy);
        } else if (!strcmp(opt, "-f")) {
            infile = fopen(arg, "r");
            if (!infile) {
                perror(arg);
                return 2;
            }
        } else if (!strcmp(opt, "-o")) {
            no = parse_vrs(arg, ovr);
        } else if (!strcmp(opt, "-s")) {
            start_inputs = atoi(arg);
        } else {
            fprintf(stderr, "host: unknown option %s\n", opt);
            return 2;
        }
    }
    if (ni && !infile && nc != ni) {
        fprintf(stderr, "host: %d inputs but %d constant values and no -f file\n", ni, nc);
        return 2;
    }

    char lib_path[4096], resources[4200];
    snprintf(lib_path, sizeof lib_path, "%s/binaries/" PLATFORM "/%s" LIB_EXT, dir, model);
    snprintf(resources, sizeof resources, URI_ROOT "%s/resources", dir);
    for (char *p = resources; *p; p++)
        if (*p == '\\') *p = '/';
    void *lib = dlopen(lib_path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        fprintf(stderr, "host: dlopen failed: %s\n", dlerror());
        return 3;
    }

    fmi2GetVersionTYPE *getVersion = (fmi2GetVersionTYPE *)need(lib, "fmi2GetVersion");
    fmi2GetTypesPlatformTYPE *getTypesPlatform = (fmi2GetTypesPlatformTYPE *)need(lib, "fmi2GetTypesPlatform");
    fmi2InstantiateTYPE *instantiate = (fmi2InstantiateTYPE *)need(lib, "fmi2Instantiate");
    fmi2SetDebugLoggingTYPE *setDebugLogging = (fmi2SetDebugLoggingTYPE *)need(lib, "fmi2SetDebugLogging");
    fmi2SetupExperimentTYPE *setupExperiment = (fmi2SetupExperimentTYPE *)need(lib, "fmi2SetupExperiment");
    fmi2EnterInitializationModeTYPE *enterInit =
        (fmi2EnterInitializationModeTYPE *)need(lib, "fmi2EnterInitializationMode");
    fmi2ExitInitializationModeTYPE *exitInit = (fmi2ExitInitializationModeTYPE *)need(lib, "fmi2ExitInitializationMode");
    fmi2SetRealTYPE *setReal = (fmi2SetRealTYPE *)need(lib, "fmi2SetReal");
    fmi2GetRealTYPE *getReal = (fmi2GetRealTYPE *)need(lib, "fmi2GetReal");
    fmi2DoStepTYPE *doStep = (fmi2DoStepTYPE *)need(lib, "fmi2DoStep");
    fmi2TerminateTYPE *terminate = (fmi2TerminateTYPE *)need(lib, "fmi2Terminate");
    fmi2FreeInstanceTYPE *freeInstance = (fmi2FreeInstanceTYPE *)need(lib, "fmi2FreeInstance");

    if (strcmp(getVersion(), "2.0") || strcmp(getTypesPlatform(), "default")) {
        fprintf(stderr, "host: unexpected FMI version %s / platform %s\n", getVersion(), getTypesPlatform());
        return 3;
    }
    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    fmi2Component c = instantiate("instance", fmi2CoSimulation, guid, resources, &callbacks, fmi2False, fmi2False);
    if (!c) {
        fprintf(stderr, "host: fmi2Instantiate returned NULL\n");
        return 3;
    }
    CHECK(setDebugLogging(c, fmi2False, 0, NULL));
    CHECK(setupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0));
    if (np) CHECK(setReal(c, pvr, (size_t)np, pval));
    CHECK(enterInit(c));
    char line[8192];
    int have_line = 0;
    if (start_inputs && ni) {
        if (infile) {
            if (!fgets(line, sizeof line, infile) || parse_reals(line, ival, MAX_VARS) < ni) return 2;
            have_line = 1; /* it is also the first step's */
        }
        CHECK(setReal(c, ivr, (size_t)ni, ival));
    }
    CHECK(exitInit(c));

    printf("time");
    for (int j = 0; j < no; j++) printf(",%u", (unsigned)ovr[j]);
    printf("\n");
    for (long k = 0; k <= steps; k++) {
        double t = (double)k * h;
        if (k > 0) CHECK(doStep(c, (double)(k - 1) * h, h, fmi2True));
        if (no) CHECK(getReal(c, ovr, (size_t)no, oval));
        printf("%.17g", t);
        for (int j = 0; j < no; j++) printf(",%.17g", oval[j]);
        printf("\n");
        if (k == steps || !ni) continue;
        /* inputs for the step starting at t: the file's line k (1-based k+1), or the constants */
        if (infile && !(k == 0 && have_line)) {
            if (!fgets(line, sizeof line, infile) || parse_reals(line, ival, MAX_VARS) < ni) {
                fprintf(stderr, "host: input file too short or malformed at step %ld\n", k);
                return 2;
            }
        }
        CHECK(setReal(c, ivr, (size_t)ni, ival));
    }
    CHECK(terminate(c));
    freeInstance(c);
    dlclose(lib);
    if (infile) fclose(infile);
    fflush(stdout);
    return 0;
}
