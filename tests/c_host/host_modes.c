/* A minimal FMI 2.0 co-simulation host in C (no Python in this process) for the controller's modes.
 *
 * Usage: host_modes <unzipped fmu dir> <model identifier> <guid> <vr v> <vr F> <vr v_s> <vr u> <vr mode> <mode>
 *                   <F> <A> <w> <k_s> <h> <steps>
 * Sets the String parameter mode, then drives the controller FMU with v(t) = A w cos(w t) (the Rig FMU's
 * sine, seen at the end of each step as in Gauss-Seidel), v_s = k_s v and a constant F, and prints u after
 * initialisation and after every step, one per line (%.17g). Exit 2 if the FMU cannot be instantiated,
 * 6 if the mode is refused.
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
    if (argc != 16) { fprintf(stderr, "usage: see host_modes.c\n"); return 1; }
    const char *dir = argv[1], *id = argv[2], *guid = argv[3];
    fmi2ValueReference vr_v = atoi(argv[4]), vr_F = atoi(argv[5]), vr_vs = atoi(argv[6]), vr_u = atoi(argv[7]);
    fmi2ValueReference vr_mode = atoi(argv[8]);
    fmi2String mode = argv[9];
    double F = atof(argv[10]), A = atof(argv[11]), w = atof(argv[12]), ks = atof(argv[13]), h = atof(argv[14]);
    int steps = atoi(argv[15]);
    char path[4096], res[4200];
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", dir, id);
    snprintf(res, sizeof res, "file://%s/resources", dir);
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "dlopen failed: %s\n", dlerror()); return 3; }
    LOAD(fmi2Instantiate) LOAD(fmi2SetupExperiment) LOAD(fmi2EnterInitializationMode) LOAD(fmi2ExitInitializationMode)
    LOAD(fmi2SetReal) LOAD(fmi2GetReal) LOAD(fmi2SetString) LOAD(fmi2DoStep) LOAD(fmi2Terminate) LOAD(fmi2FreeInstance)
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component c = fmi2Instantiate("controller", fmi2CoSimulation, guid, res, &cb, fmi2False, fmi2True);
    if (!c) { fprintf(stderr, "fmi2Instantiate returned NULL\n"); return 2; }
    if (fmi2SetString(c, &vr_mode, 1, &mode) > fmi2Warning) return 6;
    if (fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2True, steps * h) > fmi2Warning) return 4;
    double x[3] = {A * w, F, ks * A * w};
    fmi2ValueReference in[3] = {vr_v, vr_F, vr_vs};
    if (fmi2EnterInitializationMode(c) > fmi2Warning) return 4;
    if (fmi2SetReal(c, in, 3, x) > fmi2Warning) return 4;
    if (fmi2ExitInitializationMode(c) > fmi2Warning) return 6;
    double u;
    if (fmi2GetReal(c, &vr_u, 1, &u) > fmi2Warning) return 4;
    printf("%.17g\n", u);
    for (int k = 0; k < steps; k++) {
        x[0] = A * w * cos(w * ((k + 1) * h));
        x[2] = ks * x[0];
        if (fmi2SetReal(c, in, 3, x) > fmi2Warning) return 5;
        if (fmi2DoStep(c, k * h, h, fmi2True) > fmi2Warning) return 5;
        if (fmi2GetReal(c, &vr_u, 1, &u) > fmi2Warning) return 5;
        printf("%.17g\n", u);
    }
    fmi2Terminate(c);
    fmi2FreeInstance(c);
    return 0;
}
