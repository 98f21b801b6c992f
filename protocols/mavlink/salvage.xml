<?xml version="1.0"?>
<!--
  The salvage bench's MAVLink dialect: the lift controller's telemetry and its commands.

  Ids are chosen to be free in common.xml, ardupilotmega.xml and everything they include
  (checked by protocols/tests/it/mavlink_ids.rs against the XML shipped in the mavlink crate):
  message 53200, commands 47100..=47103.
-->
<mavlink>
  <include>common.xml</include>
  <version>3</version>
  <dialect>0</dialect>
  <enums>
    <enum name="SALVAGE_PHASE">
      <description>What the lift controller is doing.</description>
      <entry value="0" name="SALVAGE_PHASE_IDLE">
        <description>Not started: valves closed, waiting for MAV_CMD_SALVAGE_START.</description>
      </entry>
      <entry value="1" name="SALVAGE_PHASE_INFLATE">
        <description>Filling the bags at the initial flow until breakout is detected.</description>
      </entry>
      <entry value="2" name="SALVAGE_PHASE_ASCEND">
        <description>Following a depth reference that moves toward the target depth.</description>
      </entry>
      <entry value="3" name="SALVAGE_PHASE_HOLD">
        <description>Holding the target depth.</description>
      </entry>
      <entry value="4" name="SALVAGE_PHASE_SCHEDULE">
        <description>Playing an open-loop flow schedule.</description>
      </entry>
      <entry value="5" name="SALVAGE_PHASE_ABORT">
        <description>Aborted: fill closed, dumping gas to sink back under control.</description>
      </entry>
    </enum>
    <enum name="SALVAGE_ALARM" bitmask="true">
      <description>Conditions the lift controller reports; several may hold at once.</description>
      <entry value="1" name="SALVAGE_ALARM_SUPPLY_EXHAUSTED">
        <description>The gas supply is spent: the fill valve gives nothing more.</description>
      </entry>
      <entry value="2" name="SALVAGE_ALARM_RELIEF_OPEN">
        <description>The bags' relief valves are spilling gas.</description>
      </entry>
      <entry value="4" name="SALVAGE_ALARM_ASCENT_FAST">
        <description>Ascent speed above the configured limit.</description>
      </entry>
      <entry value="8" name="SALVAGE_ALARM_NEAR_SURFACE">
        <description>Depth below the surface margin: a breach is close.</description>
      </entry>
      <entry value="16" name="SALVAGE_ALARM_LANDED">
        <description>The load came back down on the seabed after breakout.</description>
      </entry>
      <entry value="32" name="SALVAGE_ALARM_SENSOR_STALE">
        <description>A sensor reading is older than its allowed latency.</description>
      </entry>
      <entry value="64" name="SALVAGE_ALARM_PITCH_LIMIT">
        <description>Pitch beyond the configured limit.</description>
      </entry>
    </enum>
    <enum name="MAV_CMD">
      <entry value="47100" name="MAV_CMD_SALVAGE_START" hasLocation="false" isDestination="false">
        <description>Start a lift: begin inflating toward the given target depth.</description>
        <param index="1" label="Target depth" units="m" minValue="0">Target depth below the surface.</param>
        <param index="2" label="Initial flow" units="m^3/s" minValue="0">Initial fill flow before breakout (0: the configured default).</param>
        <param index="3" reserved="true" default="0"/>
        <param index="4" reserved="true" default="0"/>
        <param index="5" reserved="true" default="0"/>
        <param index="6" reserved="true" default="0"/>
        <param index="7" reserved="true" default="0"/>
      </entry>
      <entry value="47101" name="MAV_CMD_SALVAGE_SET_TARGET_DEPTH" hasLocation="false" isDestination="false">
        <description>Change the target depth of a lift in progress.</description>
        <param index="1" label="Target depth" units="m" minValue="0">New target depth below the surface.</param>
        <param index="2" label="Ascent speed" units="m/s" minValue="0">Reference ascent speed toward it (0: the configured default).</param>
        <param index="3" reserved="true" default="0"/>
        <param index="4" reserved="true" default="0"/>
        <param index="5" reserved="true" default="0"/>
        <param index="6" reserved="true" default="0"/>
        <param index="7" reserved="true" default="0"/>
      </entry>
      <entry value="47102" name="MAV_CMD_SALVAGE_HOLD" hasLocation="false" isDestination="false">
        <description>Hold the current depth: the target becomes the depth measured now.</description>
        <param index="1" reserved="true" default="0"/>
        <param index="2" reserved="true" default="0"/>
        <param index="3" reserved="true" default="0"/>
        <param index="4" reserved="true" default="0"/>
        <param index="5" reserved="true" default="0"/>
        <param index="6" reserved="true" default="0"/>
        <param index="7" reserved="true" default="0"/>
      </entry>
      <entry value="47103" name="MAV_CMD_SALVAGE_ABORT" hasLocation="false" isDestination="false">
        <description>Abort the lift: close the fill valve and dump gas.</description>
        <param index="1" label="Dump" minValue="0" maxValue="1">Dump valve opening while aborting, 0 to 1 (0: fully open).</param>
        <param index="2" reserved="true" default="0"/>
        <param index="3" reserved="true" default="0"/>
        <param index="4" reserved="true" default="0"/>
        <param index="5" reserved="true" default="0"/>
        <param index="6" reserved="true" default="0"/>
        <param index="7" reserved="true" default="0"/>
      </entry>
    </enum>
  </enums>
  <messages>
    <message id="53200" name="SALVAGE_TELEMETRY">
      <description>The lift controller's state, sent at its control rate.</description>
      <field type="uint32_t" name="time_boot_ms" units="ms">Time since the controller booted.</field>
      <field type="float" name="depth" units="m">Measured depth of the load, positive down.</field>
      <field type="float" name="depth_rate" units="m/s">Estimated depth rate, positive down.</field>
      <field type="float" name="target_depth" units="m">Depth the controller is driving to.</field>
      <field type="float" name="pitch" units="rad">Pitch of the load, positive bow up.</field>
      <field type="float" name="pitch_rate" units="rad/s">Pitch rate, positive bow up.</field>
      <field type="float" name="gas_volume" units="m^3">Estimated gas volume in the bags.</field>
      <field type="float" name="fill_valve">Fill valve command, 0 (closed) to 1 (open).</field>
      <field type="float" name="dump_valve">Dump valve command, 0 (closed) to 1 (open).</field>
      <field type="float" name="sliding">Value of the sliding-mode controller's sliding variable.</field>
      <field type="uint16_t" name="alarms" enum="SALVAGE_ALARM" display="bitmask">Active alarms.</field>
      <field type="uint8_t" name="phase" enum="SALVAGE_PHASE">Current phase.</field>
    </message>
  </messages>
</mavlink>
