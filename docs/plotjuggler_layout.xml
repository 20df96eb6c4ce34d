<?xml version='1.0' encoding='UTF-8'?>
<root>
 <tabbed_widget name="Main Window" parent="main_window">
  <Tab containers="1" tab_name="tracking">
   <Container>
    <DockSplitter orientation="-" sizes="0.333333;0.333333;0.333333" count="3">
     <DockArea name="tracking error e = reference - feedback [rad] (JTC state)">
      <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
       <range left="0.000000" right="1.000000" top="1.000000" bottom="-1.000000"/>
       <limitY/>
       <curve name="/controller/controller_state/error/positions[0]" color="#1f77b4"/>
       <curve name="/controller/controller_state/error/positions[1]" color="#d62728"/>
       <curve name="/controller/controller_state/error/positions[2]" color="#1ac938"/>
       <curve name="/controller/controller_state/error/positions[3]" color="#ff7f0e"/>
       <curve name="/controller/controller_state/error/positions[4]" color="#f14cc1"/>
       <curve name="/controller/controller_state/error/positions[5]" color="#9467bd"/>
      </plot>
     </DockArea>
     <DockArea name="axis1: reference, modified reference, observer and true link angle [rad]">
      <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
       <range left="0.000000" right="1.000000" top="1.000000" bottom="-1.000000"/>
       <limitY/>
       <curve name="/fj/controller_state/data[0]" color="#1f77b4"/>
       <curve name="/fj/controller_state/data[2]" color="#d62728"/>
       <curve name="/fj/controller_state/data[3]" color="#1ac938"/>
       <curve name="/fj/link_state_true/axis1/position" color="#ff7f0e"/>
      </plot>
     </DockArea>
     <DockArea name="axis2: reference, modified reference, observer and true link angle [rad]">
      <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
       <range left="0.000000" right="1.000000" top="1.000000" bottom="-1.000000"/>
       <limitY/>
       <curve name="/fj/controller_state/data[7]" color="#1f77b4"/>
       <curve name="/fj/controller_state/data[9]" color="#d62728"/>
       <curve name="/fj/controller_state/data[10]" color="#1ac938"/>
       <curve name="/fj/link_state_true/axis2/position" color="#ff7f0e"/>
      </plot>
     </DockArea>
    </DockSplitter>
   </Container>
  </Tab>
  <Tab containers="1" tab_name="torque">
   <Container>
    <DockSplitter orientation="-" sizes="0.500000;0.500000" count="2">
     <DockArea name="motor torque command [N m]">
      <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
       <range left="0.000000" right="1.000000" top="1.000000" bottom="-1.000000"/>
       <limitY/>
       <curve name="/fj/torque_command/axis1/effort" color="#1f77b4"/>
       <curve name="/fj/torque_command/axis2/effort" color="#d62728"/>
       <curve name="/fj/torque_command/axis3/effort" color="#1ac938"/>
       <curve name="/fj/torque_command/axis4/effort" color="#ff7f0e"/>
       <curve name="/fj/torque_command/axis5/effort" color="#f14cc1"/>
       <curve name="/fj/torque_command/axis6/effort" color="#9467bd"/>
      </plot>
     </DockArea>
     <DockArea name="input modification s per joint">
      <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
       <range left="0.000000" right="1.000000" top="1.000000" bottom="-1.000000"/>
       <limitY/>
       <curve name="/fj/controller_state/data[5]" color="#1f77b4"/>
       <curve name="/fj/controller_state/data[12]" color="#d62728"/>
       <curve name="/fj/controller_state/data[19]" color="#1ac938"/>
       <curve name="/fj/controller_state/data[26]" color="#ff7f0e"/>
       <curve name="/fj/controller_state/data[33]" color="#f14cc1"/>
       <curve name="/fj/controller_state/data[40]" color="#9467bd"/>
      </plot>
     </DockArea>
    </DockSplitter>
   </Container>
  </Tab>
  <Tab containers="1" tab_name="observer">
   <Container>
    <DockSplitter orientation="-" sizes="0.333333;0.333333;0.333333" count="3">
     <DockArea name="observer link angle estimate [rad]">
      <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
       <range left="0.000000" right="1.000000" top="1.000000" bottom="-1.000000"/>
       <limitY/>
       <curve name="/fj/controller_state/data[3]" color="#1f77b4"/>
       <curve name="/fj/controller_state/data[10]" color="#d62728"/>
       <curve name="/fj/controller_state/data[17]" color="#1ac938"/>
       <curve name="/fj/controller_state/data[24]" color="#ff7f0e"/>
       <curve name="/fj/controller_state/data[31]" color="#f14cc1"/>
       <curve name="/fj/controller_state/data[38]" color="#9467bd"/>
      </plot>
     </DockArea>
     <DockArea name="observer link velocity estimate [rad/s]">
      <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
       <range left="0.000000" right="1.000000" top="1.000000" bottom="-1.000000"/>
       <limitY/>
       <curve name="/fj/controller_state/data[4]" color="#1f77b4"/>
       <curve name="/fj/controller_state/data[11]" color="#d62728"/>
       <curve name="/fj/controller_state/data[18]" color="#1ac938"/>
       <curve name="/fj/controller_state/data[25]" color="#ff7f0e"/>
       <curve name="/fj/controller_state/data[32]" color="#f14cc1"/>
       <curve name="/fj/controller_state/data[39]" color="#9467bd"/>
      </plot>
     </DockArea>
     <DockArea name="true link velocity [rad/s] (simulation only)">
      <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
       <range left="0.000000" right="1.000000" top="1.000000" bottom="-1.000000"/>
       <limitY/>
       <curve name="/fj/link_state_true/axis1/velocity" color="#1f77b4"/>
       <curve name="/fj/link_state_true/axis2/velocity" color="#d62728"/>
       <curve name="/fj/link_state_true/axis3/velocity" color="#1ac938"/>
       <curve name="/fj/link_state_true/axis4/velocity" color="#ff7f0e"/>
       <curve name="/fj/link_state_true/axis5/velocity" color="#f14cc1"/>
       <curve name="/fj/link_state_true/axis6/velocity" color="#9467bd"/>
      </plot>
     </DockArea>
    </DockSplitter>
   </Container>
  </Tab>
  <currentTabIndex index="0"/>
 </tabbed_widget>
 <use_relative_time_offset enabled="1"/>
 <previouslyLoaded_Datafiles/>
 <customMathEquations/>
 <snippets/>
</root>
