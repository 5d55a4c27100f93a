"""A plain fmpy host, as a user would write it: one FMU, 1000 steps, normal exit.

Usage: ``python fmpy_plain.py FMU [N_STEPS]``. Nothing special at exit (no os._exit):
the process ends through the interpreter's normal finalisation and the C exit handlers.
"""
import shutil
import sys

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

fmu = sys.argv[1]
n = int(sys.argv[2]) if len(sys.argv) > 2 else 1000
md = read_model_description(fmu)
unz = extract(fmu)
s = FMU2Slave(guid=md.guid, unzipDirectory=unz, modelIdentifier=md.coSimulation.modelIdentifier, instanceName="x")
s.instantiate()
s.setupExperiment(startTime=0.0)
s.enterInitializationMode()
s.exitInitializationMode()
outs = [v.valueReference for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
h = 1e-3
for k in range(n):
    s.doStep(currentCommunicationPoint=k * h, communicationStepSize=h)
y = s.getReal(outs) if outs else []
s.terminate()
s.freeInstance()
shutil.rmtree(unz, ignore_errors=True)
print("ok", len(y))
