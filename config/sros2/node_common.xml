<?xml version="1.0" encoding="UTF-8"?>
<!-- What every node of the graph needs: its parameter services, parameter events, rosout,
     and /clock under use_sim_time. -->
<profile>
  <topics publish="ALLOW" subscribe="ALLOW">
    <topic>/parameter_events</topic>
  </topics>
  <topics subscribe="ALLOW">
    <topic>/clock</topic>
  </topics>
  <topics publish="ALLOW">
    <topic>/rosout</topic>
  </topics>
  <services reply="ALLOW" request="ALLOW">
    <service>~describe_parameters</service>
    <service>~get_parameter_types</service>
    <service>~get_parameters</service>
    <service>~list_parameters</service>
    <service>~set_parameters</service>
    <service>~set_parameters_atomically</service>
  </services>
</profile>
