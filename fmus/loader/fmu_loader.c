/* cosim FMU loader: makes a pythonfmu FMU loadable by hosts that are not Python processes.
 *
 * pythonfmu's binary does not link libpython (PythonFMU issue #202): a C/C++ host that
 * dlopen()s it with RTLD_LOCAL fails with "undefined symbol: _Py_NoneStruct". This
 * library takes its place as binaries/linux64/<model>.so and, on the first
 * fmi2Instantiate:
 *
 *   1. if no Python is in the process yet (no global Py_IsInitialized), loads libpython
 *      with RTLD_GLOBAL, sets PYTHONHOME / PYTHONPATH (unless already set) so the
 *      embedded interpreter finds the environment the FMU was built with, and
 *      initialises the interpreter (it is never finalised, see below);
 *   2. loads the real pythonfmu binary, <model>_pythonfmu.so next to it, RTLD_LOCAL;
 *   3. forwards every FMI 2.0 call to it.
 *
 * Where Python lives is read from <model>.python next to this library (written at
 * build time: libpython path, PYTHONHOME, PYTHONPATH, one per line) and can be
 * overridden with COSIM_LIBPYTHON, COSIM_PYTHONHOME and COSIM_PYTHONPATH. If anything
 * is missing the FMU logs an error through the host's logger and fmi2Instantiate
 * returns NULL, so the host fails cleanly.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>
#include "fmi2Functions.h"

static void *real = NULL;
static char err[2048];

/* pythonfmu 0.7.0's teardown destroys its global std::shared_ptr<PyState> twice: once as a
   C++ static object (an exit handler registered when the library is loaded) and once more
   from its __attribute__((destructor)) finalizePythonInterpreter(), which runs later (from
   _dl_fini) and assigns nullptr to the already destroyed shared_ptr. That second release
   reads and frees the freed control block (valgrind: "Invalid read of size 4 at
   finalizePythonInterpreter ... inside a block of size 128 free'd ... by
   __run_exit_handlers"), which corrupted the heap at exit in every kind of host (plain fmpy
   scripts: "corrupted double-linked list", dask workers: "free(): corrupted unsorted
   chunks"). The cause is the order, so this loader fixes the order: right after loading the
   real library it registers release_pystate() with atexit(). Exit handlers run in reverse
   order of registration, and handlers of a library that is unloaded earlier run at its
   dlclose(), so release_pystate() always runs before the static destructor: it calls the
   library's own finalizePythonInterpreter(), which releases the live shared_ptr (PyState is
   destroyed while it still exists; in our hosts Python was initialised by the host or by
   this loader, so PyState owns no interpreter and finalises nothing). The static destructor
   and the destructor function then see an empty shared_ptr and touch no heap memory. The
   host's own exit path is unchanged (no _exit, no skipped exit handlers). */
static void (*p_finalize)(void) = NULL;
static void release_pystate(void) { if (p_finalize) { void (*f)(void) = p_finalize; p_finalize = NULL; f(); } }

#define FN(name) static name##TYPE *p_##name = NULL;
FN(fmi2SetDebugLogging) FN(fmi2Instantiate) FN(fmi2FreeInstance) FN(fmi2SetupExperiment)
FN(fmi2EnterInitializationMode) FN(fmi2ExitInitializationMode) FN(fmi2Terminate) FN(fmi2Reset)
FN(fmi2GetReal) FN(fmi2GetInteger) FN(fmi2GetBoolean) FN(fmi2GetString) FN(fmi2SetReal) FN(fmi2SetInteger)
FN(fmi2SetBoolean) FN(fmi2SetString) FN(fmi2GetFMUstate) FN(fmi2SetFMUstate) FN(fmi2FreeFMUstate)
FN(fmi2SerializedFMUstateSize) FN(fmi2SerializeFMUstate) FN(fmi2DeSerializeFMUstate)
FN(fmi2GetDirectionalDerivative) FN(fmi2SetRealInputDerivatives) FN(fmi2GetRealOutputDerivatives)
FN(fmi2DoStep) FN(fmi2CancelStep) FN(fmi2GetStatus) FN(fmi2GetRealStatus) FN(fmi2GetIntegerStatus)
FN(fmi2GetBooleanStatus) FN(fmi2GetStringStatus)

static void chomp(char *s) { size_t n = strlen(s); while (n && (s[n - 1] == '\n' || s[n - 1] == '\r')) s[--n] = 0; }

static int load(void) {
    if (real) return 0;
    Dl_info info;
    if (!dladdr((void *)&load, &info) || !info.dli_fname) { snprintf(err, sizeof err, "cannot locate the FMU binary"); return -1; }
    char base[1024];
    snprintf(base, sizeof base, "%s", info.dli_fname);
    char *dot = strrchr(base, '.');
    if (dot) *dot = 0; /* .../binaries/linux64/<model> */
    char cfg[1100], lib[1100];
    snprintf(cfg, sizeof cfg, "%s.python", base);
    snprintf(lib, sizeof lib, "%s_pythonfmu.so", base);
    char libpy[1024] = "", home[1024] = "", path[8192] = "";
    FILE *f = fopen(cfg, "r");
    if (f) {
        if (fgets(libpy, sizeof libpy, f)) chomp(libpy);
        if (fgets(home, sizeof home, f)) chomp(home);
        if (fgets(path, sizeof path, f)) chomp(path);
        fclose(f);
    }
    if (getenv("COSIM_LIBPYTHON")) snprintf(libpy, sizeof libpy, "%s", getenv("COSIM_LIBPYTHON"));
    if (getenv("COSIM_PYTHONHOME")) snprintf(home, sizeof home, "%s", getenv("COSIM_PYTHONHOME"));
    if (getenv("COSIM_PYTHONPATH")) snprintf(path, sizeof path, "%s", getenv("COSIM_PYTHONPATH"));
    if (!dlsym(RTLD_DEFAULT, "Py_IsInitialized")) { /* not a Python process: bring Python in */
        /* Put this library into the global scope ahead of libpython, so that its no-op
           Py_Finalize/Py_FinalizeEx (below) are what pythonfmu's exit-time finaliser
           calls. That finaliser reads an already destroyed object (valgrind: invalid read
           in finalizePythonInterpreter) and finalising the interpreter from there
           corrupted the C host's heap at exit. */
        dlopen(info.dli_fname, RTLD_NOW | RTLD_GLOBAL | RTLD_NOLOAD);
        if (!libpy[0]) { snprintf(err, sizeof err, "Python not found: no libpython in %s and COSIM_LIBPYTHON unset", cfg); return -1; }
        if (!dlopen(libpy, RTLD_NOW | RTLD_GLOBAL)) { snprintf(err, sizeof err, "Python not found: cannot load %s (%s)", libpy, dlerror()); return -1; }
        if (home[0]) setenv("PYTHONHOME", home, 0);
        if (path[0]) setenv("PYTHONPATH", path, 0);
        /* Initialise Python here and never finalise it: pythonfmu then sees an initialised
           interpreter and does not call Py_Finalize from a static destructor at process
           exit, which corrupted the heap of C hosts. The GIL is released for pythonfmu's
           PyGILState_Ensure. */
        void (*init)(int) = (void (*)(int))dlsym(RTLD_DEFAULT, "Py_InitializeEx");
        void *(*save)(void) = (void *(*)(void))dlsym(RTLD_DEFAULT, "PyEval_SaveThread");
        if (!init || !save) { snprintf(err, sizeof err, "Python not usable: %s lacks Py_InitializeEx", libpy); return -1; }
        init(0);
        save();
    }
    real = dlopen(lib, RTLD_NOW | RTLD_LOCAL);
    if (!real) { snprintf(err, sizeof err, "cannot load %s (%s)", lib, dlerror()); return -1; }
#define SYM(name) p_##name = (name##TYPE *)dlsym(real, #name); if (!p_##name) { snprintf(err, sizeof err, "%s missing in %s", #name, lib); return -1; }
    SYM(fmi2SetDebugLogging) SYM(fmi2Instantiate) SYM(fmi2FreeInstance) SYM(fmi2SetupExperiment)
    SYM(fmi2EnterInitializationMode) SYM(fmi2ExitInitializationMode) SYM(fmi2Terminate) SYM(fmi2Reset)
    SYM(fmi2GetReal) SYM(fmi2GetInteger) SYM(fmi2GetBoolean) SYM(fmi2GetString) SYM(fmi2SetReal) SYM(fmi2SetInteger)
    SYM(fmi2SetBoolean) SYM(fmi2SetString) SYM(fmi2GetFMUstate) SYM(fmi2SetFMUstate) SYM(fmi2FreeFMUstate)
    SYM(fmi2SerializedFMUstateSize) SYM(fmi2SerializeFMUstate) SYM(fmi2DeSerializeFMUstate)
    SYM(fmi2GetDirectionalDerivative) SYM(fmi2SetRealInputDerivatives) SYM(fmi2GetRealOutputDerivatives)
    SYM(fmi2DoStep) SYM(fmi2CancelStep) SYM(fmi2GetStatus) SYM(fmi2GetRealStatus) SYM(fmi2GetIntegerStatus)
    SYM(fmi2GetBooleanStatus) SYM(fmi2GetStringStatus)
    p_finalize = (void (*)(void))dlsym(real, "finalizePythonInterpreter");
    if (p_finalize && atexit(release_pystate) != 0) p_finalize = NULL;
    return 0;
}

/* see load(): shadows libpython's in C hosts only */
void Py_Finalize(void) {}
int Py_FinalizeEx(void) { return 0; }

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String res,
                              const fmi2CallbackFunctions *cb, fmi2Boolean visible, fmi2Boolean logging) {
    if (load() != 0) {
        if (cb && cb->logger) cb->logger(cb->componentEnvironment, name, fmi2Error, "logStatusError", "%s", err);
        else fprintf(stderr, "cosim FMU loader: %s\n", err);
        return NULL;
    }
    return p_fmi2Instantiate(name, type, guid, res, cb, visible, logging);
}

/* everything else needs an instance, so the real library is loaded */
fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean a, size_t n, const fmi2String b[]) { return p_fmi2SetDebugLogging(c, a, n, b); }
void fmi2FreeInstance(fmi2Component c) { if (p_fmi2FreeInstance) p_fmi2FreeInstance(c); }
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean a, fmi2Real b, fmi2Real d, fmi2Boolean e, fmi2Real f) { return p_fmi2SetupExperiment(c, a, b, d, e, f); }
fmi2Status fmi2EnterInitializationMode(fmi2Component c) { return p_fmi2EnterInitializationMode(c); }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) { return p_fmi2ExitInitializationMode(c); }
fmi2Status fmi2Terminate(fmi2Component c) { return p_fmi2Terminate(c); }
fmi2Status fmi2Reset(fmi2Component c) { return p_fmi2Reset(c); }
fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference v[], size_t n, fmi2Real x[]) { return p_fmi2GetReal(c, v, n, x); }
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference v[], size_t n, fmi2Integer x[]) { return p_fmi2GetInteger(c, v, n, x); }
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference v[], size_t n, fmi2Boolean x[]) { return p_fmi2GetBoolean(c, v, n, x); }
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference v[], size_t n, fmi2String x[]) { return p_fmi2GetString(c, v, n, x); }
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference v[], size_t n, const fmi2Real x[]) { return p_fmi2SetReal(c, v, n, x); }
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference v[], size_t n, const fmi2Integer x[]) { return p_fmi2SetInteger(c, v, n, x); }
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference v[], size_t n, const fmi2Boolean x[]) { return p_fmi2SetBoolean(c, v, n, x); }
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference v[], size_t n, const fmi2String x[]) { return p_fmi2SetString(c, v, n, x); }
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) { return p_fmi2GetFMUstate(c, s); }
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { return p_fmi2SetFMUstate(c, s); }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) { return p_fmi2FreeFMUstate(c, s); }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n) { return p_fmi2SerializedFMUstateSize(c, s, n); }
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) { return p_fmi2SerializeFMUstate(c, s, b, n); }
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s) { return p_fmi2DeSerializeFMUstate(c, b, n, s); }
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference a[], size_t na, const fmi2ValueReference b[], size_t nb, const fmi2Real x[], fmi2Real y[]) { return p_fmi2GetDirectionalDerivative(c, a, na, b, nb, x, y); }
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference v[], size_t n, const fmi2Integer o[], const fmi2Real x[]) { return p_fmi2SetRealInputDerivatives(c, v, n, o, x); }
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference v[], size_t n, const fmi2Integer o[], fmi2Real x[]) { return p_fmi2GetRealOutputDerivatives(c, v, n, o, x); }
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean b) { return p_fmi2DoStep(c, t, h, b); }
fmi2Status fmi2CancelStep(fmi2Component c) { return p_fmi2CancelStep(c); }
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v) { return p_fmi2GetStatus(c, k, v); }
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v) { return p_fmi2GetRealStatus(c, k, v); }
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v) { return p_fmi2GetIntegerStatus(c, k, v); }
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v) { return p_fmi2GetBooleanStatus(c, k, v); }
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v) { return p_fmi2GetStringStatus(c, k, v); }
