<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="SupplierDamper" guid="{5b0f2c1e-3d6a-4f2b-9a77-supplier0001}"
  description="Supplier-style damper: mm/s, kN, force positive in extension" generationTool="hand-written C (cosim tests)"
  variableNamingConvention="flat" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="SupplierDamper" canHandleVariableCommunicationStepSize="true"/>
  <UnitDefinitions>
    <Unit name="mm/s"><BaseUnit m="1" s="-1" factor="0.001"/></Unit>
    <Unit name="kN"><BaseUnit kg="1" m="1" s="-2" factor="1000"/></Unit>
    <Unit name="V"><BaseUnit kg="1" m="2" s="-3" A="-1"/></Unit>
    <Unit name="s"><BaseUnit s="1"/></Unit>
    <Unit name="1"><BaseUnit/></Unit>
  </UnitDefinitions>
  <DefaultExperiment startTime="0" stopTime="1" stepSize="0.001"/>
  <ModelVariables>
    <ScalarVariable name="piston_velocity" valueReference="0" causality="input" variability="continuous" description="piston velocity, positive in compression">
      <Real unit="mm/s" start="0"/></ScalarVariable>
    <ScalarVariable name="command_voltage" valueReference="1" causality="input" variability="continuous" description="valve command">
      <Real unit="V" start="1.5"/></ScalarVariable>
    <ScalarVariable name="damping_force" valueReference="2" causality="output" variability="continuous" initial="calculated" description="force, positive when resisting extension">
      <Real unit="kN"/></ScalarVariable>
    <ScalarVariable name="n_units" valueReference="3" causality="parameter" variability="fixed" description="dampers in parallel">
      <Real unit="1" start="2"/></ScalarVariable>
    <ScalarVariable name="valve_tau" valueReference="4" causality="parameter" variability="fixed" description="valve time constant">
      <Real unit="s" start="0.0065"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs><Unknown index="3" dependencies="1" dependenciesKind="dependent"/></Outputs>
    <InitialUnknowns><Unknown index="3"/></InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
