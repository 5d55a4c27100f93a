/* A supplier-style damper FMU (FMI 2.0 co-simulation) written in C, for cosim's tests.
 *
 * Its own conventions, unlike ours: velocity "piston_velocity" in mm/s (positive in
 * compression), force "damping_force" in kN and positive when it resists EXTENSION
 * (the opposite sign of ours), command "command_voltage" in V. The physics is our
 * black-box damper (hard/soft table interpolation [39], voltage scaling [40] with the
 * 0.5 V fail-safe, first-order valve [41] discretised exactly), so swapped in through a
 * port map it must reproduce our damper FMU. The tables come from tables.h, generated
 * by the test from models/curves.py.
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include "fmi2Functions.h"
#include "tables.h"

enum { VR_V = 0, VR_U = 1, VR_F = 2, VR_N = 3, VR_TAU = 4, NVR = 5 };

typedef struct {
    double x[NVR];
    double f;
    int ready;
    fmi2CallbackFunctions cb;
    char name[128];
} Damper;

static double interp(const double *F, double v) {
    int i = 0;
    while (i < N_TABLE - 2 && v >= V_TABLE[i + 1]) i++;
    return F[i] + (F[i + 1] - F[i]) / (V_TABLE[i + 1] - V_TABLE[i]) * (v - V_TABLE[i]);
}

static double vsc(double u) {
    if (u < 0.5) return 0.6;
    if (u > 3.0) return 1.0;
    return (u - 0.5) / 2.5;
}

static void output(Damper *d) {
    double v = d->x[VR_V] / 1000.0; /* mm/s -> m/s */
    double F = d->x[VR_N] * (d->f * interp(F_HARD, v) + (1.0 - d->f) * interp(F_SOFT, v)); /* N, + resists compression */
    d->x[VR_F] = -F / 1000.0; /* kN, + resists extension */
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }
fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]) { return fmi2OK; }

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String res,
                              const fmi2CallbackFunctions *cb, fmi2Boolean visible, fmi2Boolean logging) {
    Damper *d = calloc(1, sizeof(Damper));
    if (!d) return NULL;
    d->cb = *cb;
    strncpy(d->name, name ? name : "supplier", sizeof d->name - 1);
    d->x[VR_U] = 1.5;
    d->x[VR_N] = 2.0;
    d->x[VR_TAU] = 0.0065;
    return d;
}
void fmi2FreeInstance(fmi2Component c) { free(c); }
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean a, fmi2Real b, fmi2Real t0, fmi2Boolean e, fmi2Real t1) { return fmi2OK; }
fmi2Status fmi2EnterInitializationMode(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Damper *d = c;
    d->f = vsc(d->x[VR_U]);
    d->ready = 1;
    output(d);
    return fmi2OK;
}
fmi2Status fmi2Terminate(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2Reset(fmi2Component c) { return fmi2OK; }

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real value[]) {
    Damper *d = c;
    if (!d->ready) { d->f = vsc(d->x[VR_U]); output(d); }
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= NVR) return fmi2Error;
        value[i] = d->x[vr[i]];
    }
    return fmi2OK;
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real value[]) {
    Damper *d = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= NVR || vr[i] == VR_F) return fmi2Error;
        d->x[vr[i]] = value[i];
    }
    return fmi2OK;
}
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSet) {
    Damper *d = c;
    double a = exp(-h / d->x[VR_TAU]);
    d->f = a * d->f + (1.0 - a) * vsc(d->x[VR_U]);
    output(d);
    return isfinite(d->x[VR_F]) ? fmi2OK : fmi2Error;
}

#define UNSUPPORTED return fmi2Error;
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]) { UNSUPPORTED }
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]) { UNSUPPORTED }
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]) { UNSUPPORTED }
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]) { UNSUPPORTED }
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]) { UNSUPPORTED }
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]) { UNSUPPORTED }
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) { UNSUPPORTED }
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { UNSUPPORTED }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) { UNSUPPORTED }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n) { UNSUPPORTED }
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) { UNSUPPORTED }
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s) { UNSUPPORTED }
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz, const fmi2Real dz[], fmi2Real dv[]) { UNSUPPORTED }
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer o[], const fmi2Real v[]) { UNSUPPORTED }
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer o[], fmi2Real v[]) { UNSUPPORTED }
fmi2Status fmi2CancelStep(fmi2Component c) { UNSUPPORTED }
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *v) { UNSUPPORTED }
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *v) { UNSUPPORTED }
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *v) { UNSUPPORTED }
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *v) { UNSUPPORTED }
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *v) { UNSUPPORTED }
