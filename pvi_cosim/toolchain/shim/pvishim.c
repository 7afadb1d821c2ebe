/*
 * pvishim: lets a pythonfmu FMU run in a C host (see docs/fmu-hosts.md).
 *
 * pythonfmu's linux64 binary calls into libpython but does not link it (pythonfmu issue #202). At
 * build time, pvi_cosim.build adds this library and libpython as NEEDED entries of the FMU's .so
 * (with RUNPATH $ORIGIN and the build interpreter's LIBDIR), so that the .so itself relocates even
 * when a host dlopen()s it with RTLD_LOCAL. That is not enough for Python's C-extension modules
 * (math, _struct, ...): they are dlopen()ed later by the interpreter and look Python's symbols up
 * in the global scope, where a privately loaded libpython is not. This constructor, which runs
 * before the FMU's code, therefore
 *   1. does nothing if the process already runs an initialized Python (fmpy, libcosimpy, ...);
 *   2. otherwise promotes libpython to RTLD_GLOBAL (the copy just loaded, else the build's file);
 *   3. pins the interpreter the FMU was built for: if that libpython is the build interpreter's
 *      file, and unless PYTHONHOME is set, it calls
 *      Py_SetPythonHome(<build interpreter's sys.base_prefix>), so that the stdlib is not looked for
 *      beside whatever `python3` is first on the host's PATH, and Py_SetProgramName(<its base
 *      executable>) so that sys.executable is that interpreter, not the PATH's `python3`. The
 *      host's environment is not changed (setenv("PYTHONHOME", ..., 0) only if libpython has no
 *      Py_SetPythonHome).
 * Set PVI_SHIM_DEBUG=1 to have it report what it did on stderr.
 *
 * pvishim_config.h (written by pvi_cosim/shim.py) defines PVI_LIBPYTHON_SONAME,
 * PVI_LIBPYTHON_PATH, PVI_PYTHON_HOME (narrow) and PVI_PYTHON_HOME_W (wide) string literals, and
 * PVI_PYTHON_EXECUTABLE_W (wide) if the build interpreter's executable is known.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <limits.h>
#include <link.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <wchar.h>

#include "pvishim_config.h"

static void *libpython_handle; /* never closed: libpython must outlive every FMU instance */

/* Whether `handle` is the build interpreter's libpython file (not one found elsewhere). */
static int is_build_libpython(void *handle) {
    struct link_map *map = NULL;
    char loaded[PATH_MAX], built[PATH_MAX];
    if (dlinfo(handle, RTLD_DI_LINKMAP, &map) != 0 || !map || !map->l_name) return 0;
    if (!realpath(map->l_name, loaded) || !realpath(PVI_LIBPYTHON_PATH, built)) return 0;
    return strcmp(loaded, built) == 0;
}

static void debug(const char *what, const char *detail) {
    const char *flag = getenv("PVI_SHIM_DEBUG");
    if (flag && *flag && *flag != '0') fprintf(stderr, "pvishim: %s%s%s\n", what, detail ? ": " : "", detail ? detail : "");
}

__attribute__((constructor)) static void pvishim_init(void) {
    int (*is_initialized)(void) = (int (*)(void))dlsym(RTLD_DEFAULT, "Py_IsInitialized");
    if (is_initialized && is_initialized()) {
        debug("Python already initialized in this process; nothing to do", NULL);
        return;
    }
    libpython_handle = dlopen(PVI_LIBPYTHON_SONAME, RTLD_NOW | RTLD_NOLOAD | RTLD_GLOBAL);
    if (!libpython_handle) libpython_handle = dlopen(PVI_LIBPYTHON_PATH, RTLD_NOW | RTLD_GLOBAL);
    if (!libpython_handle) {
        debug("could not load libpython", dlerror());
        return;
    }
    debug("libpython promoted to RTLD_GLOBAL", PVI_LIBPYTHON_SONAME);
    if (!is_build_libpython(libpython_handle)) {
        debug("libpython is not the build interpreter's; its home is not pinned", PVI_LIBPYTHON_PATH);
        return;
    }
    if (getenv("PYTHONHOME")) {
        debug("PYTHONHOME is set; left as it is", getenv("PYTHONHOME"));
        return;
    }
    void (*set_home)(const wchar_t *) = (void (*)(const wchar_t *))dlsym(libpython_handle, "Py_SetPythonHome");
    if (set_home) {
        static const wchar_t home[] = PVI_PYTHON_HOME_W; /* Py_SetPythonHome keeps the pointer */
        set_home(home);
        debug("Py_SetPythonHome", PVI_PYTHON_HOME);
#ifdef PVI_PYTHON_EXECUTABLE_W
        void (*set_program)(const wchar_t *) =
            (void (*)(const wchar_t *))dlsym(libpython_handle, "Py_SetProgramName");
        if (set_program) {
            static const wchar_t program[] = PVI_PYTHON_EXECUTABLE_W;
            set_program(program);
            debug("Py_SetProgramName", "the build interpreter's base executable");
        }
#endif
    } else {
        setenv("PYTHONHOME", PVI_PYTHON_HOME, 0);
        debug("PYTHONHOME set", PVI_PYTHON_HOME);
    }
}
