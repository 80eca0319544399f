<?xml version="1.0" encoding="UTF-8"?>
<!-- Written by hand, as another tool would export it (tests/fmus/modelica_filter/filter.c):
     Modelica-style dotted, indexed and quoted names; Real, Integer, Boolean and String
     parameters. -->
<fmiModelDescription fmiVersion="2.0" modelName="modelica_filter" guid="{6a3c1f0e-2b7d-4e39-9d51-3f0c8e2a7b14}"
    description="cascaded first-order low-pass on a 2-vector (test FMU with Modelica-style names)"
    generationTool="hand-written" variableNamingConvention="structured" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="modelica_filter" canHandleVariableCommunicationStepSize="true"/>
  <UnitDefinitions>
    <Unit name="N"><BaseUnit kg="1" m="1" s="-2"/></Unit>
    <Unit name="s"><BaseUnit s="1"/></Unit>
  </UnitDefinitions>
  <DefaultExperiment startTime="0" stopTime="1" stepSize="0.001"/>
  <ModelVariables>
    <!-- 1 --><ScalarVariable name="u[1]" valueReference="0" causality="input" variability="continuous" description="input, first element"><Real start="0" unit="N"/></ScalarVariable>
    <!-- 2 --><ScalarVariable name="u[2]" valueReference="1" causality="input" variability="continuous" description="input, second element"><Real start="0" unit="N"/></ScalarVariable>
    <!-- 3 --><ScalarVariable name="lowpass.T" valueReference="2" causality="parameter" variability="fixed" description="time constant of each stage"><Real start="0.05" unit="s" min="1e-6"/></ScalarVariable>
    <!-- 4 --><ScalarVariable name="lowpass.k" valueReference="3" causality="parameter" variability="fixed" description="gain"><Real start="1"/></ScalarVariable>
    <!-- 5 --><ScalarVariable name="lowpass.y[1]" valueReference="4" causality="output" variability="continuous" initial="calculated"><Real unit="N"/></ScalarVariable>
    <!-- 6 --><ScalarVariable name="lowpass.y[2]" valueReference="5" causality="output" variability="continuous" initial="calculated"><Real unit="N"/></ScalarVariable>
    <!-- 7 --><ScalarVariable name="lowpass.y_norm" valueReference="6" causality="output" variability="continuous" initial="calculated" description="|y|"><Real unit="N"/></ScalarVariable>
    <!-- 8 --><ScalarVariable name="body.frame_a.r_0[1]" valueReference="7" causality="output" variability="continuous" initial="calculated"><Real/></ScalarVariable>
    <!-- 9 --><ScalarVariable name="body.frame_a.r_0[2]" valueReference="8" causality="output" variability="continuous" initial="calculated"><Real/></ScalarVariable>
    <!-- 10 --><ScalarVariable name="body.frame_a.r_0[3]" valueReference="9" causality="output" variability="continuous" initial="calculated"><Real/></ScalarVariable>
    <!-- 11 --><ScalarVariable name="monitor.'u.norm'" valueReference="10" causality="output" variability="continuous" initial="calculated" description="|u| now"><Real unit="N"/></ScalarVariable>
    <!-- 12 --><ScalarVariable name="lowpass.stages" valueReference="0" causality="parameter" variability="fixed" description="stages in the cascade"><Integer start="1" min="1" max="4"/></ScalarVariable>
    <!-- 13 --><ScalarVariable name="lowpass.bypass" valueReference="0" causality="parameter" variability="fixed" description="y = k u, no filtering"><Boolean start="false"/></ScalarVariable>
    <!-- 14 --><ScalarVariable name="label" valueReference="0" causality="parameter" variability="fixed" description="a name, only stored"><String start="filter"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="5" dependencies="1 2"/>
      <Unknown index="6" dependencies="1 2"/>
      <Unknown index="7" dependencies="1 2"/>
      <Unknown index="8" dependencies="1 2"/>
      <Unknown index="9" dependencies="1 2"/>
      <Unknown index="10" dependencies=""/>
      <Unknown index="11" dependencies="1 2"/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="5" dependencies="1 2 3 4 12 13"/>
      <Unknown index="6" dependencies="1 2 3 4 12 13"/>
      <Unknown index="7" dependencies="1 2 3 4 12 13"/>
      <Unknown index="8" dependencies="1 2 3 4 12 13"/>
      <Unknown index="9" dependencies="1 2 3 4 12 13"/>
      <Unknown index="10" dependencies=""/>
      <Unknown index="11" dependencies="1 2"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
