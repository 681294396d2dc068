<?xml version="1.0" encoding="UTF-8"?>
<!--
  SROS2 access-control policy of one joint of hasel_ssm_ros (policy format 0.2.0).
  One enclave per node, /hasel_ssm_ros/<node>; only the safety_supervisor may publish
  muscle_command, the one topic the plant obeys.  Relative topics resolve in the profile's
  namespace: for a joint in a namespace (say /elbow), set ns="/elbow" on every profile.
  README "Security" shows how to use it.
-->
<policy version="0.2.0" xmlns:xi="http://www.w3.org/2001/XInclude">
  <contexts>
    <context path="/hasel_ssm_ros/joint_sim">
      <profiles>
        <profile ns="/" node="joint_sim">
          <xi:include href="node_common.xml" xpointer="xpointer(/profile/*)"/>
          <topics subscribe="ALLOW">
            <topic>muscle_command</topic>
          </topics>
          <topics publish="ALLOW">
            <topic>/clock</topic>
            <topic>joint_states</topic>
            <topic>plant_fault</topic>
          </topics>
        </profile>
      </profiles>
    </context>
    <context path="/hasel_ssm_ros/hardware_bridge">
      <profiles>
        <profile ns="/" node="hardware_bridge">
          <xi:include href="node_common.xml" xpointer="xpointer(/profile/*)"/>
          <topics subscribe="ALLOW">
            <topic>muscle_command</topic>
          </topics>
          <topics publish="ALLOW">
            <topic>joint_states</topic>
            <topic>plant_fault</topic>
          </topics>
        </profile>
      </profiles>
    </context>
    <context path="/hasel_ssm_ros/reference">
      <profiles>
        <profile ns="/" node="reference">
          <xi:include href="node_common.xml" xpointer="xpointer(/profile/*)"/>
          <topics publish="ALLOW">
            <topic>reference</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>trajectory</topic>
            <topic>joint_command</topic>
          </topics>
        </profile>
      </profiles>
    </context>
    <context path="/hasel_ssm_ros/excitation">
      <profiles>
        <profile ns="/" node="excitation">
          <xi:include href="node_common.xml" xpointer="xpointer(/profile/*)"/>
          <topics subscribe="ALLOW">
            <topic>joint_states</topic>
          </topics>
          <topics publish="ALLOW">
            <topic>excitation</topic>
          </topics>
        </profile>
      </profiles>
    </context>
    <context path="/hasel_ssm_ros/feedforward">
      <profiles>
        <profile ns="/" node="feedforward">
          <xi:include href="node_common.xml" xpointer="xpointer(/profile/*)"/>
          <topics subscribe="ALLOW">
            <topic>joint_states</topic>
            <topic>reference</topic>
          </topics>
          <topics publish="ALLOW">
            <topic>feedforward</topic>
          </topics>
        </profile>
      </profiles>
    </context>
    <context path="/hasel_ssm_ros/pi_feedback">
      <profiles>
        <profile ns="/" node="pi_feedback">
          <xi:include href="node_common.xml" xpointer="xpointer(/profile/*)"/>
          <topics subscribe="ALLOW">
            <topic>feedforward</topic>
            <topic>joint_states</topic>
            <topic>muscle_command</topic>
            <topic>reference</topic>
          </topics>
          <topics publish="ALLOW">
            <topic>feedback</topic>
            <topic>pi_feedback/controller_state</topic>
          </topics>
        </profile>
      </profiles>
    </context>
    <context path="/hasel_ssm_ros/clutch_scheduler">
      <profiles>
        <profile ns="/" node="clutch_scheduler">
          <xi:include href="node_common.xml" xpointer="xpointer(/profile/*)"/>
          <topics subscribe="ALLOW">
            <topic>excitation</topic>
            <topic>feedback</topic>
            <topic>feedforward</topic>
            <topic>muscle_command</topic>
            <topic>reference</topic>
          </topics>
          <topics publish="ALLOW">
            <topic>muscle_request</topic>
          </topics>
        </profile>
      </profiles>
    </context>
    <context path="/hasel_ssm_ros/safety_supervisor">
      <profiles>
        <profile ns="/" node="safety_supervisor">
          <xi:include href="node_common.xml" xpointer="xpointer(/profile/*)"/>
          <topics subscribe="ALLOW">
            <topic>joint_states</topic>
            <topic>muscle_request</topic>
            <topic>plant_fault</topic>
          </topics>
          <topics publish="ALLOW">
            <topic>/diagnostics</topic>
            <topic>muscle_command</topic>
          </topics>
        </profile>
      </profiles>
    </context>
    <context path="/hasel_ssm_ros/recorder">
      <profiles>
        <profile ns="/" node="recorder">
          <xi:include href="node_common.xml" xpointer="xpointer(/profile/*)"/>
          <topics subscribe="ALLOW">
            <topic>excitation</topic>
            <topic>feedback</topic>
            <topic>feedforward</topic>
            <topic>joint_states</topic>
            <topic>muscle_command</topic>
            <topic>muscle_request</topic>
            <topic>reference</topic>
          </topics>
        </profile>
      </profiles>
    </context>
    <context path="/hasel_ssm_ros/trainer">
      <profiles>
        <profile ns="/" node="trainer">
          <xi:include href="node_common.xml" xpointer="xpointer(/profile/*)"/>
          <services request="ALLOW">
            <service>feedforward/set_parameters</service>
          </services>
        </profile>
      </profiles>
    </context>
  </contexts>
</policy>
