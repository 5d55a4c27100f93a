"""A plain fmpy host that reports the status of every FMI call (no cosim code in this process).

Usage: ``python fmpy_status.py FMU [NAME=VALUE ...]``. Instantiates the FMU (logging on), sets the given
parameters (an int for Integer variables, a float for Real, text for String) before initialisation, runs
``steps`` 1 ms steps (default 3) and reads the Real outputs. Prints one line per call, ``<call> ok`` or
``<call> status <n>`` (fmpy raises on a status above warning: the status is taken from the exception),
``instantiate NULL`` if instantiation failed, and every message of the FMU's logger as
``log <status> <message>``. Stops at the first failed call and then tries one more ``doStep``, as a host
that ignores a status would, to show what it returns.
"""
import shutil
import sys

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, fmi2CallbackAllocateMemoryTYPE, \
    fmi2CallbackFreeMemoryTYPE

STATUS = ["ok", "warning", "discard", "error", "fatal", "pending"]


def log(env, instance, status, category, message):
    print(f"log {STATUS[status] if 0 <= status < 6 else status} {message.decode(errors='replace')}", flush=True)


def main() -> int:
    fmu = sys.argv[1]
    settings = dict(a.split("=", 1) for a in sys.argv[2:])
    steps = int(settings.pop("steps", "3"))
    md = read_model_description(fmu)
    var = {v.name: v for v in md.modelVariables}
    unz = extract(fmu)
    cb = fmi2CallbackFunctions()
    cb.logger = fmi2CallbackLoggerTYPE(log)
    from fmpy import calloc, free

    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    s = FMU2Slave(guid=md.guid, unzipDirectory=unz, modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName="host")
    try:
        s.instantiate(callbacks=cb, loggingOn=True)
    except Exception as exc:  # fmpy: "Failed to instantiate model" when fmi2Instantiate returns NULL
        print(f"instantiate NULL ({exc})", flush=True)
        return 0
    print("instantiate ok", flush=True)
    outs = [v.valueReference for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
    calls = [("setupExperiment", lambda: s.setupExperiment(startTime=0.0, stopTime=steps * 1e-3))]
    for name, text in settings.items():
        v = var[name]
        value = int(text) if v.type == "Integer" else float(text) if v.type == "Real" else text
        setter = {"Integer": s.setInteger, "Real": s.setReal, "String": s.setString}[v.type]
        calls.append((f"set {name}", lambda setter=setter, vr=v.valueReference, value=value: setter([vr], [value])))
    calls += [("enterInitializationMode", s.enterInitializationMode),
              ("exitInitializationMode", s.exitInitializationMode)]
    calls += [(f"doStep {k}", lambda k=k: s.doStep(currentCommunicationPoint=k * 1e-3, communicationStepSize=1e-3))
              for k in range(steps)]
    calls += [("getReal", lambda: print("outputs", s.getReal(outs), flush=True))]
    failed = False
    for name, call in calls:
        try:
            call()
            print(f"{name} ok", flush=True)
        except Exception as exc:  # fmpy's FMICallException carries the status
            print(f"{name} status {getattr(exc, 'status', repr(exc))}", flush=True)
            failed = True
            break
    if failed:
        try:
            s.doStep(currentCommunicationPoint=0.0, communicationStepSize=1e-3)
            print("doStep after the failure ok", flush=True)
        except Exception as exc:
            print(f"doStep after the failure status {getattr(exc, 'status', repr(exc))}", flush=True)
    s.freeInstance()
    shutil.rmtree(unz, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
