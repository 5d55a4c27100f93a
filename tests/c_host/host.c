/* A minimal FMI 2.0 co-simulation host in C (no Python in this process) for cosim's tests.
 *
 * Usage: host <unzipped fmu dir> <model identifier> <guid> <vr v> <vr F> <vr u> <F> <A> <w> <h> <steps>
 *             [<vr v_s> <vr mode> <mode> <k_s>]
 * Drives the controller FMU with v(t) = A w cos(w t) (the Rig FMU's sine at its time t = k h + h, seen at the end of
 * each step as in Gauss-Seidel) and a constant F, and prints u after initialisation and after
 * every step, one per line (%.17g), then "fmi <version>". With the four optional arguments it
 * first sets the String parameter mode and also drives v_s = k_s v. Exit 2 if the FMU cannot be
 * instantiated, 6 if the mode is refused.
 */
#include <dlfcn.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "fmi2Functions.h"

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String cat, fmi2String msg, ...) {
    va_list ap;
    va_start(ap, msg);
    fprintf(stderr, "[%s] %s: ", cat ? cat : "", name ? name : "");
    vfprintf(stderr, msg, ap);
    fprintf(stderr, "\n");
    va_end(ap);
}

#define LOAD(name) name##TYPE *name = (name##TYPE *)dlsym(lib, #name); if (!name) { fprintf(stderr, "missing %s\n", #name); return 3; }

int main(int argc, char **argv) {
    if (argc != 12 && argc != 16) { fprintf(stderr, "usage: see host.c\n"); return 1; }
    const char *dir = argv[1], *id = argv[2], *guid = argv[3];
    fmi2ValueReference vr_v = atoi(argv[4]), vr_F = atoi(argv[5]), vr_u = atoi(argv[6]);
    double F = atof(argv[7]), A = atof(argv[8]), w = atof(argv[9]), h = atof(argv[10]);
    int steps = atoi(argv[11]);
    int modes = argc == 16;
    fmi2ValueReference vr_vs = modes ? atoi(argv[12]) : 0, vr_mode = modes ? atoi(argv[13]) : 0;
    fmi2String mode = modes ? argv[14] : NULL;
    double ks = modes ? atof(argv[15]) : 0.0;
    char path[4096], res[4200];
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", dir, id);
    snprintf(res, sizeof res, "file://%s/resources", dir);
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "dlopen failed: %s\n", dlerror()); return 3; }
    LOAD(fmi2Instantiate) LOAD(fmi2SetupExperiment) LOAD(fmi2EnterInitializationMode) LOAD(fmi2ExitInitializationMode)
    LOAD(fmi2SetReal) LOAD(fmi2GetReal) LOAD(fmi2SetString) LOAD(fmi2DoStep) LOAD(fmi2Terminate) LOAD(fmi2FreeInstance)
    LOAD(fmi2GetVersion)
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component c = fmi2Instantiate("controller", fmi2CoSimulation, guid, res, &cb, fmi2False, fmi2True);
    if (!c) { fprintf(stderr, "fmi2Instantiate returned NULL\n"); return 2; }
    if (modes && fmi2SetString(c, &vr_mode, 1, &mode) > fmi2Warning) return 6;
    if (fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2True, steps * h) > fmi2Warning) return 4;
    double x[3] = {A * w, F, ks * A * w};
    fmi2ValueReference in[3] = {vr_v, vr_F, vr_vs};
    size_t n_in = modes ? 3 : 2;
    if (fmi2EnterInitializationMode(c) > fmi2Warning) return 4;
    if (fmi2SetReal(c, in, n_in, x) > fmi2Warning) return 4;
    if (fmi2ExitInitializationMode(c) > fmi2Warning) return modes ? 6 : 4;
    double u;
    if (fmi2GetReal(c, &vr_u, 1, &u) > fmi2Warning) return 4;
    printf("%.17g\n", u);
    for (int k = 0; k < steps; k++) {
        x[0] = A * w * cos(w * (k * h + h));  /* the Rig's time: t_k + h with t_k = k h, to the bit */
        x[2] = ks * x[0];
        if (fmi2SetReal(c, in, n_in, x) > fmi2Warning) return 5;
        if (fmi2DoStep(c, k * h, h, fmi2True) > fmi2Warning) return 5;
        if (fmi2GetReal(c, &vr_u, 1, &u) > fmi2Warning) return 5;
        printf("%.17g\n", u);
    }
    fmi2Terminate(c);
    fmi2FreeInstance(c);
    printf("fmi %s\n", fmi2GetVersion());
    return 0;
}
