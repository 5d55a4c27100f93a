/* An FMI 2.0 co-simulation host in C that prints the status of every call, for cosim's FMI status tests.
 *
 * Usage: status_host <unzipped fmu dir> <model identifier> <guid> <command> ...
 *
 * Commands (each one FMI call on one instance, "inst" first):
 *   inst [nolog]        fmi2Instantiate (loggingOn true, or false with "nolog")
 *   setup <stop>        fmi2SetupExperiment(start 0, stop)
 *   enter | exit        fmi2EnterInitializationMode | fmi2ExitInitializationMode
 *   setr <vr> <x>  seti <vr> <n>  setb <vr> <0|1>  sets <vr> <text>
 *   getr <vr>  geti <vr>  getb <vr>  gets <vr>
 *   step <t> <h>        fmi2DoStep
 *   term | reset | free fmi2Terminate | fmi2Reset | fmi2FreeInstance
 *   terminated          fmi2GetBooleanStatus(fmi2Terminated)
 *
 * Prints one line per call on stdout, "<command> <status>" (ok warning discard error fatal pending), followed
 * by the value read for a get ("%.17g" for Reals); "inst NULL" when fmi2Instantiate returns NULL. Every message
 * of the FMU's logger is printed on stdout as "log <status> <category>: <message>", in call order.
 * Exit 0 after the last command, 2 on bad usage, 3 if the binary cannot be loaded.
 */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "fmi2Functions.h"

static const char *NAMES[] = {"ok", "warning", "discard", "error", "fatal", "pending"};

static const char *sname(fmi2Status s) { return (s >= 0 && s <= 5) ? NAMES[s] : "illegal"; }

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String cat, fmi2String msg, ...) {
    (void)env;
    (void)name;
    char buf[4096];
    va_list ap;
    va_start(ap, msg);
    vsnprintf(buf, sizeof buf, msg, ap);
    va_end(ap);
    for (char *p = buf; *p; p++)
        if (*p == '\n') *p = ' ';
    printf("log %s %s: %s\n", sname(status), cat ? cat : "", buf);
    fflush(stdout);
}

#define LOAD(name) name##TYPE *name = (name##TYPE *)dlsym(lib, #name); if (!name) { fprintf(stderr, "missing %s\n", #name); return 3; }
#define NEED(k) if (i + (k) >= argc) { fprintf(stderr, "%s needs %d argument(s)\n", cmd, k); return 2; }

int main(int argc, char **argv) {
    if (argc < 5) { fprintf(stderr, "usage: see status_host.c\n"); return 2; }
    const char *dir = argv[1], *id = argv[2], *guid = argv[3];
    char path[4096], res[4200];
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", dir, id);
    snprintf(res, sizeof res, "file://%s/resources", dir);
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "dlopen failed: %s\n", dlerror()); return 3; }
    LOAD(fmi2Instantiate) LOAD(fmi2SetupExperiment) LOAD(fmi2EnterInitializationMode) LOAD(fmi2ExitInitializationMode)
    LOAD(fmi2SetReal) LOAD(fmi2GetReal) LOAD(fmi2SetInteger) LOAD(fmi2GetInteger) LOAD(fmi2SetBoolean)
    LOAD(fmi2GetBoolean) LOAD(fmi2SetString) LOAD(fmi2GetString) LOAD(fmi2DoStep) LOAD(fmi2Terminate) LOAD(fmi2Reset)
    LOAD(fmi2FreeInstance) LOAD(fmi2GetBooleanStatus)
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component c = NULL;
    for (int i = 4; i < argc; i++) {
        const char *cmd = argv[i];
        fmi2Status st;
        if (!strcmp(cmd, "inst")) {
            int log = !(i + 1 < argc && !strcmp(argv[i + 1], "nolog"));
            if (!log) i++;
            c = fmi2Instantiate("inst", fmi2CoSimulation, guid, res, &cb, fmi2False, log ? fmi2True : fmi2False);
            printf("inst %s\n", c ? "ok" : "NULL");
            fflush(stdout);
            if (!c) return 0;
            continue;
        }
        if (!c) { fprintf(stderr, "%s before inst\n", cmd); return 2; }
        if (!strcmp(cmd, "setup")) { NEED(1) st = fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2True, atof(argv[++i])); }
        else if (!strcmp(cmd, "enter")) st = fmi2EnterInitializationMode(c);
        else if (!strcmp(cmd, "exit")) st = fmi2ExitInitializationMode(c);
        else if (!strcmp(cmd, "step")) { NEED(2) double t = atof(argv[i + 1]), h = atof(argv[i + 2]); i += 2; st = fmi2DoStep(c, t, h, fmi2True); }
        else if (!strcmp(cmd, "term")) st = fmi2Terminate(c);
        else if (!strcmp(cmd, "reset")) st = fmi2Reset(c);
        else if (!strcmp(cmd, "free")) { fmi2FreeInstance(c); c = NULL; printf("free\n"); fflush(stdout); continue; }
        else if (!strcmp(cmd, "terminated")) {
            fmi2Boolean b = fmi2False;
            st = fmi2GetBooleanStatus(c, fmi2Terminated, &b);
            printf("%s %s %d\n", cmd, sname(st), (int)b);
            fflush(stdout);
            continue;
        } else if (!strcmp(cmd, "setr") || !strcmp(cmd, "seti") || !strcmp(cmd, "setb") || !strcmp(cmd, "sets")) {
            NEED(2)
            fmi2ValueReference vr = (fmi2ValueReference)strtoul(argv[i + 1], NULL, 10);
            const char *val = argv[i + 2];
            i += 2;
            if (cmd[3] == 'r') { fmi2Real x = atof(val); st = fmi2SetReal(c, &vr, 1, &x); }
            else if (cmd[3] == 'i') { fmi2Integer x = atoi(val); st = fmi2SetInteger(c, &vr, 1, &x); }
            else if (cmd[3] == 'b') { fmi2Boolean x = atoi(val) ? fmi2True : fmi2False; st = fmi2SetBoolean(c, &vr, 1, &x); }
            else st = fmi2SetString(c, &vr, 1, &val);
        } else if (!strcmp(cmd, "getr") || !strcmp(cmd, "geti") || !strcmp(cmd, "getb") || !strcmp(cmd, "gets")) {
            NEED(1)
            fmi2ValueReference vr = (fmi2ValueReference)strtoul(argv[++i], NULL, 10);
            if (cmd[3] == 'r') { fmi2Real x = -12345.0; st = fmi2GetReal(c, &vr, 1, &x); printf("%s %s %.17g\n", cmd, sname(st), x); }
            else if (cmd[3] == 'i') { fmi2Integer x = -12345; st = fmi2GetInteger(c, &vr, 1, &x); printf("%s %s %d\n", cmd, sname(st), x); }
            else if (cmd[3] == 'b') { fmi2Boolean x = 7; st = fmi2GetBoolean(c, &vr, 1, &x); printf("%s %s %d\n", cmd, sname(st), (int)x); }
            else { fmi2String x = NULL; st = fmi2GetString(c, &vr, 1, &x); printf("%s %s %s\n", cmd, sname(st), x ? x : "(null)"); }
            fflush(stdout);
            continue;
        } else { fprintf(stderr, "unknown command %s\n", cmd); return 2; }
        printf("%s %s\n", cmd, sname(st));
        fflush(stdout);
    }
    if (c) fmi2FreeInstance(c);
    return 0;
}
