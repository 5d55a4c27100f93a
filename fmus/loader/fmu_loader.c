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
 *
 * Honest status. pythonfmu returns fmi2OK from every call whose Python method returned,
 * whatever the slave logged, and fmi2Discard from a step the slave refused; a Python
 * exception that reaches it gives fmi2Fatal after it has released the instance's Python
 * objects (which fmi2FreeInstance releases again). Our slaves (fmus/cosim_slave.py) never
 * raise: they log a failure with status error, once. So this loader wraps each instance:
 *
 *   - pythonfmu gets this loader's logger (relay), always with logging on; the relay notes
 *     the worst status logged during the current call and passes the message on to the
 *     host's logger (each '%' doubled, so a '%' in it is text): errors and fatals always, the rest when
 *     the host has logging on for its category (fmi2Instantiate, fmi2SetDebugLogging);
 *   - a call during which an error was logged returns fmi2Error, a step the slave refused
 *     returns fmi2Error (never fmi2Discard: our models have no recoverable step failure);
 *   - after the first fmi2Error every call returns fmi2Error without reaching the model
 *     (fmi2Get* still fill in values: NaN for the outputs, from the slave), until a
 *     successful fmi2Reset; the reason was logged once, when it happened;
 *   - after fmi2Fatal (Python itself failed) no call reaches pythonfmu again: every call
 *     returns fmi2Fatal, fmi2GetReal gives NaN, fmi2FreeInstance frees only the wrapper
 *     (pythonfmu's instance is leaked rather than released twice);
 *   - fmi2Instantiate returns NULL when the slave's constructor logged an error (a Python
 *     without a package that the configuration needs): an empty fmi2GetReal right after
 *     instantiation delivers the messages pythonfmu queued in the constructor.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <math.h>
#include <stdarg.h>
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

/* one instance as the host sees it */
typedef struct {
    fmi2Component real;               /* pythonfmu's instance */
    fmi2CallbackFunctions host;       /* the host's callbacks */
    fmi2CallbackFunctions mine;       /* given to pythonfmu: relay() as logger, this wrapper as environment */
    char name[256];
    fmi2Status worst;                 /* worst status logged during the current call */
    fmi2Status failed;                /* fmi2OK, or fmi2Error / fmi2Fatal once the instance has failed */
    int host_logging;                 /* the host's loggingOn */
    size_t n_categories;              /* the host's categories (0: all) */
    char **categories;
} Wrap;

static int wanted(const Wrap *w, fmi2Status status, fmi2String category) {
    if (status >= fmi2Error) return 1; /* a failure always reaches the host */
    if (!w->host_logging) return 0;
    if (w->n_categories == 0) return 1;
    for (size_t i = 0; i < w->n_categories; i++)
        if (category && strcmp(category, w->categories[i]) == 0) return 1;
    return 0;
}

/* pass ``text`` to the host's logger as a format without arguments, each '%' doubled: a host that formats
   (C, fmpy's proxy) prints the text, one that does not (a bare ctypes callback) still gets the text */
static void pass_on(const fmi2CallbackFunctions *cb, fmi2String name, fmi2Status status, fmi2String category,
                    const char *text) {
    if (!cb || !cb->logger) { fprintf(stderr, "cosim FMU loader: %s\n", text); return; }
    size_t n = strlen(text), k = 0;
    char *esc = (char *)malloc(2 * n + 1);
    if (!esc) return;
    for (size_t i = 0; i < n; i++) {
        esc[k++] = text[i];
        if (text[i] == '%') esc[k++] = '%';
    }
    esc[k] = 0;
    cb->logger(cb->componentEnvironment, name, status, category, esc);
    free(esc);
}

static void forward(Wrap *w, fmi2String name, fmi2Status status, fmi2String category, const char *text) {
    if (wanted(w, status, category)) pass_on(&w->host, name ? name : w->name, status, category, text);
}

static void relay(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                  fmi2String message, ...) {
    Wrap *w = (Wrap *)env;
    if (!w) return;
    if (status > w->worst) w->worst = status;
    /* pythonfmu passes the message as the format and no arguments: it is text */
    forward(w, name, status, category, message ? message : "");
}

static void say(Wrap *w, fmi2Status status, const char *fmt, ...) {
    char buf[1024];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    if (w->worst < status) w->worst = status;
    forward(w, w->name, status,
            status == fmi2Fatal ? "logStatusFatal" : status >= fmi2Error ? "logStatusError" : "logAll", buf);
}

/* the status of a call that reached pythonfmu: the worse of what it returned and what was logged meanwhile */
static fmi2Status done(Wrap *w, fmi2Status st) {
    if (w->worst > st) st = w->worst;
    w->worst = fmi2OK;
    if (st > fmi2Fatal) st = fmi2Fatal; /* fmi2Pending or garbage: never from our slaves */
    if (st >= fmi2Error && st > w->failed) w->failed = st;
    return st;
}

#define ENTER(c) Wrap *w = (Wrap *)(c); if (!w) return fmi2Error; if (w->failed) return w->failed; w->worst = fmi2OK;

static void free_categories(Wrap *w) {
    for (size_t i = 0; i < w->n_categories; i++) free(w->categories[i]);
    free(w->categories);
    w->categories = NULL;
    w->n_categories = 0;
}

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String res,
                              const fmi2CallbackFunctions *cb, fmi2Boolean visible, fmi2Boolean logging) {
    if (load() != 0) {
        pass_on(cb, name, fmi2Error, "logStatusError", err);
        return NULL;
    }
    Wrap *w = (Wrap *)calloc(1, sizeof *w);
    if (!w) return NULL;
    if (cb) w->host = *cb;
    w->mine = w->host;
    w->mine.logger = relay;
    w->mine.componentEnvironment = w;
    snprintf(w->name, sizeof w->name, "%s", name ? name : "");
    w->host_logging = logging == fmi2True;
    w->real = p_fmi2Instantiate(name, type, guid, res, &w->mine, visible, fmi2True);
    if (!w->real) { free(w); return NULL; } /* pythonfmu has logged why (fatal) */
    /* messages the slave's constructor logged wait in pythonfmu's queue until the next call into Python */
    fmi2Real none = 0.0;
    fmi2Status st = p_fmi2GetReal(w->real, NULL, 0, &none);
    if (st > w->worst) w->worst = st;
    if (w->worst >= fmi2Error) {
        if (w->worst < fmi2Fatal) p_fmi2FreeInstance(w->real);
        free(w);
        return NULL;
    }
    w->worst = fmi2OK;
    return w;
}

void fmi2FreeInstance(fmi2Component c) {
    Wrap *w = (Wrap *)c;
    if (!w) return;
    if (w->failed < fmi2Fatal && p_fmi2FreeInstance) p_fmi2FreeInstance(w->real);
    free_categories(w);
    free(w);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cats[]) {
    Wrap *w = (Wrap *)c;
    if (!w) return fmi2Error;
    /* pythonfmu keeps logging everything to relay(), which filters for the host */
    free_categories(w);
    w->host_logging = on == fmi2True;
    if (n > 0 && cats) {
        w->categories = (char **)calloc(n, sizeof(char *));
        if (!w->categories) return fmi2Error;
        for (size_t i = 0; i < n; i++) w->categories[w->n_categories++] = strdup(cats[i] ? cats[i] : "");
    }
    return w->failed ? w->failed : fmi2OK;
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean a, fmi2Real b, fmi2Real d, fmi2Boolean e, fmi2Real f) { ENTER(c) return done(w, p_fmi2SetupExperiment(w->real, a, b, d, e, f)); }
fmi2Status fmi2EnterInitializationMode(fmi2Component c) { ENTER(c) return done(w, p_fmi2EnterInitializationMode(w->real)); }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) { ENTER(c) return done(w, p_fmi2ExitInitializationMode(w->real)); }
fmi2Status fmi2Terminate(fmi2Component c) { ENTER(c) return done(w, p_fmi2Terminate(w->real)); }

fmi2Status fmi2Reset(fmi2Component c) {
    Wrap *w = (Wrap *)c;
    if (!w) return fmi2Error;
    if (w->failed == fmi2Fatal) return fmi2Fatal;
    w->worst = fmi2OK;
    fmi2Status st = p_fmi2Reset(w->real); /* a new Python instance */
    fmi2Real none = 0.0;
    if (st < fmi2Error) { fmi2Status q = p_fmi2GetReal(w->real, NULL, 0, &none); if (q > st) st = q; }
    if (w->worst > st) st = w->worst;
    w->worst = fmi2OK;
    w->failed = st >= fmi2Error ? st : fmi2OK;
    return st > fmi2Fatal ? fmi2Fatal : st;
}

/* getters after a failure: the slave fills in the values (NaN outputs), the status stays the failure's */
#define GETTER(fn, T, dead_value)                                                                   \
    fmi2Status fn(fmi2Component c, const fmi2ValueReference v[], size_t n, T x[]) {                 \
        Wrap *w = (Wrap *)c;                                                                       \
        if (!w) return fmi2Error;                                                                  \
        if (w->failed == fmi2Fatal) { for (size_t i = 0; i < n; i++) x[i] = dead_value; return fmi2Fatal; } \
        fmi2Status was = w->failed;                                                                \
        w->worst = fmi2OK;                                                                         \
        fmi2Status st = done(w, p_##fn(w->real, v, n, x));                                         \
        return st > was ? st : was;                                                                \
    }
GETTER(fmi2GetReal, fmi2Real, NAN)
GETTER(fmi2GetInteger, fmi2Integer, 0)
GETTER(fmi2GetBoolean, fmi2Boolean, fmi2False)
GETTER(fmi2GetString, fmi2String, "")

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference v[], size_t n, const fmi2Real x[]) { ENTER(c) return done(w, p_fmi2SetReal(w->real, v, n, x)); }
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference v[], size_t n, const fmi2Integer x[]) { ENTER(c) return done(w, p_fmi2SetInteger(w->real, v, n, x)); }
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference v[], size_t n, const fmi2Boolean x[]) { ENTER(c) return done(w, p_fmi2SetBoolean(w->real, v, n, x)); }
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference v[], size_t n, const fmi2String x[]) { ENTER(c) return done(w, p_fmi2SetString(w->real, v, n, x)); }
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) { ENTER(c) return done(w, p_fmi2GetFMUstate(w->real, s)); }
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { ENTER(c) return done(w, p_fmi2SetFMUstate(w->real, s)); }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) {
    Wrap *w = (Wrap *)c;
    if (!w) return fmi2Error;
    if (w->failed == fmi2Fatal) return fmi2Fatal;
    w->worst = fmi2OK;
    return done(w, p_fmi2FreeFMUstate(w->real, s));
}
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n) { ENTER(c) return done(w, p_fmi2SerializedFMUstateSize(w->real, s, n)); }
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) { ENTER(c) return done(w, p_fmi2SerializeFMUstate(w->real, s, b, n)); }
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s) { ENTER(c) return done(w, p_fmi2DeSerializeFMUstate(w->real, b, n, s)); }

/* functions the model description does not offer: pythonfmu refuses them with fmi2Error; a host's call
   to one is the host's mistake, not a failure of the model, so it does not fail the instance */
#define UNOFFERED(call)                                                                             \
    Wrap *w = (Wrap *)c;                                                                           \
    if (!w) return fmi2Error;                                                                      \
    if (w->failed == fmi2Fatal) return fmi2Fatal;                                                  \
    fmi2Status st = call;                                                                          \
    w->worst = fmi2OK;                                                                             \
    return st > w->failed ? st : w->failed;
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference a[], size_t na, const fmi2ValueReference b[], size_t nb, const fmi2Real x[], fmi2Real y[]) { UNOFFERED(p_fmi2GetDirectionalDerivative(w->real, a, na, b, nb, x, y)) }
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference v[], size_t n, const fmi2Integer o[], const fmi2Real x[]) { UNOFFERED(p_fmi2SetRealInputDerivatives(w->real, v, n, o, x)) }
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference v[], size_t n, const fmi2Integer o[], fmi2Real x[]) { UNOFFERED(p_fmi2GetRealOutputDerivatives(w->real, v, n, o, x)) }
fmi2Status fmi2CancelStep(fmi2Component c) { UNOFFERED(p_fmi2CancelStep(w->real)) }

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean b) {
    ENTER(c)
    fmi2Status st = p_fmi2DoStep(w->real, t, h, b);
    if (st == fmi2Discard) { /* the slave refused the step; it has logged why, or it failed earlier */
        if (w->worst < fmi2Error) say(w, fmi2Error, "fmi2DoStep at t=%g s: the model refused the step", t);
        st = fmi2Error;
    }
    return done(w, st);
}

/* status inquiries: after a failure they answer with the failure's status */
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v) { UNOFFERED(p_fmi2GetStatus(w->real, k, v)) }
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v) { UNOFFERED(p_fmi2GetRealStatus(w->real, k, v)) }
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v) { UNOFFERED(p_fmi2GetIntegerStatus(w->real, k, v)) }
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v) { UNOFFERED(p_fmi2GetBooleanStatus(w->real, k, v)) }
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v) { UNOFFERED(p_fmi2GetStringStatus(w->real, k, v)) }
