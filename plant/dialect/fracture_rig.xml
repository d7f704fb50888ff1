<?xml version="1.0"?>
<!--
  fracture-teleop rig dialect: the wire form of plant/interface.py.

  Message ids 48000-48099 are reserved for this project (a private range that no
  dialect shipped with pymavlink 2.4.50 uses). common.xml (and through it
  standard.xml and minimal.xml) is included so HEARTBEAT and STATUSTEXT are the
  standard ones and ground-station tools can show them.

  Units: SI throughout, also in the field names (_m, _mps, _n, _nm, _hz, _usec).
  Sign convention (plant/interface.py): +x toward the proximal fragment;
  fz_n is the paper's Fz (tissue tension +, bone contact -).

  Versions (docs/protocol.md, "Dialect versions"; new fields only as MAVLink 2 extensions, so
  every version decodes every other's messages, a missing extension reading as 0):
    1: the messages below without the commander lease;
    2: RIG_AXIS_CONFIG.commander_lease_ms and RIG_STATUS.commander_idle_ms (the commander lease).

  Python code is generated from this file by pymavlink's mavgen at first use
  (plant/dialect/__init__.py); never edit or commit generated code.
-->
<mavlink>
  <include>common.xml</include>
  <version>2</version>
  <dialect>48</dialect>
  <enums>
    <enum name="RIG_AXIS_MODE">
      <description>Drive mode (plant.interface.AxisMode).</description>
      <entry value="0" name="RIG_AXIS_MODE_DISABLED">
        <description>Power stage off, brake engaged; no motion.</description>
      </entry>
      <entry value="1" name="RIG_AXIS_MODE_VELOCITY">
        <description>Velocity servo: setpoint is a velocity in m/s.</description>
      </entry>
      <entry value="2" name="RIG_AXIS_MODE_POSITION">
        <description>Position servo: setpoint is a position in m.</description>
      </entry>
    </enum>
    <enum name="RIG_DRIVE_FAULT" bitmask="true">
      <description>Drive fault bits (plant.interface.DriveFault).</description>
      <entry value="1" name="RIG_DRIVE_FAULT_COMMAND_TIMEOUT">
        <description>No valid command within the command timeout: decelerating within the drive's limit, then holding.</description>
      </entry>
      <entry value="2" name="RIG_DRIVE_FAULT_FORCE_LIMIT">
        <description>Motor force saturated at its limit.</description>
      </entry>
      <entry value="4" name="RIG_DRIVE_FAULT_POSITION_LIMIT">
        <description>At a hard or soft travel limit.</description>
      </entry>
      <entry value="8" name="RIG_DRIVE_FAULT_FOLLOWING_ERROR">
        <description>The servo cannot follow the setpoint.</description>
      </entry>
      <entry value="16" name="RIG_DRIVE_FAULT_COMMAND_REFUSED">
        <description>The last command was outside the drive's limits and was not executed.</description>
      </entry>
      <entry value="32" name="RIG_DRIVE_FAULT_ESTOP">
        <description>Emergency-stop input active.</description>
      </entry>
      <entry value="64" name="RIG_DRIVE_FAULT_INTERNAL">
        <description>Drive-internal failure.</description>
      </entry>
    </enum>
    <enum name="RIG_SENSOR_FLAG" bitmask="true">
      <description>Force-sample validity bits (plant.interface.SensorFlag).</description>
      <entry value="1" name="RIG_SENSOR_FLAG_SATURATED">
        <description>At least one channel at the end of its range (value clipped).</description>
      </entry>
      <entry value="2" name="RIG_SENSOR_FLAG_INVALID">
        <description>The sensor reports the value as not trustworthy.</description>
      </entry>
      <entry value="4" name="RIG_SENSOR_FLAG_GAP_BEFORE">
        <description>One or more samples before this one were lost at the sensor.</description>
      </entry>
    </enum>
    <enum name="RIG_FT_CHANNEL" bitmask="true">
      <description>Which force/torque channels of a sample are measured; the others are sent as 0.</description>
      <entry value="1" name="RIG_FT_CHANNEL_FX"/>
      <entry value="2" name="RIG_FT_CHANNEL_FY"/>
      <entry value="4" name="RIG_FT_CHANNEL_FZ"/>
      <entry value="8" name="RIG_FT_CHANNEL_TX"/>
      <entry value="16" name="RIG_FT_CHANNEL_TY"/>
      <entry value="32" name="RIG_FT_CHANNEL_TZ"/>
    </enum>
  </enums>
  <messages>
    <message id="48000" name="RIG_AXIS_COMMAND">
      <description>Setpoint for one axis drive (plant.interface.AxisCommand). Must be signed when the rig has a signing key. The drive refuses (does not execute) a command outside its limits and reports it in RIG_STATUS and STATUSTEXT. One commander at a time: the first source (transport address, system/component id and session_id) whose command enables the drive (mode not DISABLED) commands it until it sends DISABLED or its commands stop for the commander lease (RIG_AXIS_CONFIG.commander_lease_ms; the drive's command timeout if that is 0); commands of any other source, DISABLED included, are refused (RIG_STATUS.commands_refused_busy, STATUSTEXT). Without a new valid command within RIG_AXIS_CONFIG.command_timeout_ms the drive decelerates within its limit and holds.</description>
      <field type="uint64_t" name="time_usec" units="us">Sender's clock when the command was issued.</field>
      <field type="uint32_t" name="seq">Per-sender command counter.</field>
      <field type="float" name="setpoint">Velocity in m/s (mode VELOCITY) or position in m (mode POSITION), +x toward the proximal fragment; ignored when DISABLED.</field>
      <field type="float" name="vel_limit_mps" units="m/s">Velocity magnitude limit for this command.</field>
      <field type="float" name="force_limit_n" units="N">Drive force magnitude limit for this command.</field>
      <field type="uint8_t" name="target_system">Rig system id (0: any).</field>
      <field type="uint8_t" name="target_component">Rig component id (0: any).</field>
      <field type="uint8_t" name="axis">Axis index, 0 for the single reduction axis.</field>
      <field type="uint8_t" name="mode" enum="RIG_AXIS_MODE">Drive mode.</field>
      <extensions/>
      <field type="uint32_t" name="session_id">Commander session: a random nonzero number the sender picks at start and sends in every command, so that it can recognise itself in RIG_STATUS.commander_session; 0 = none (the sender is known by its address only).</field>
    </message>
    <message id="48001" name="RIG_AXIS_STATE">
      <description>Drive telemetry for one axis (plant.interface.AxisState).</description>
      <field type="uint64_t" name="time_usec" units="us">Drive's clock.</field>
      <field type="float" name="pos_m" units="m">Axis position, +x toward the proximal fragment, zero at encoder home.</field>
      <field type="float" name="vel_mps" units="m/s">Axis velocity.</field>
      <field type="float" name="drive_force_n" units="N">Force the motor applies (from current).</field>
      <field type="uint32_t" name="faults" enum="RIG_DRIVE_FAULT" display="bitmask">Active drive faults.</field>
      <field type="uint32_t" name="command_seq">seq of the last command the drive accepted.</field>
      <field type="uint8_t" name="axis">Axis index.</field>
      <field type="uint8_t" name="mode" enum="RIG_AXIS_MODE">Drive mode.</field>
    </message>
    <message id="48002" name="RIG_FORCE_SAMPLE">
      <description>One force/torque sensor sample (plant.interface.ForceSample carries fz_n as force_n). Sent at RIG_SENSOR_CONFIG.sample_rate_hz.</description>
      <field type="uint64_t" name="time_usec" units="us">Sensor's clock at sampling.</field>
      <field type="uint32_t" name="seq">Sensor sample counter; a jump means lost samples.</field>
      <field type="float" name="fz_n" units="N">Fz, along +x: tissue tension +, bone contact -.</field>
      <field type="float" name="fx_n" units="N">Fx (0 unless channels has FX).</field>
      <field type="float" name="fy_n" units="N">Fy (0 unless channels has FY).</field>
      <field type="float" name="tx_nm" units="N.m">Torque about x (0 unless channels has TX).</field>
      <field type="float" name="ty_nm" units="N.m">Torque about y (0 unless channels has TY).</field>
      <field type="float" name="tz_nm" units="N.m">Torque about z (0 unless channels has TZ).</field>
      <field type="uint16_t" name="flags" enum="RIG_SENSOR_FLAG" display="bitmask">Validity flags.</field>
      <field type="uint8_t" name="channels" enum="RIG_FT_CHANNEL" display="bitmask">Measured channels.</field>
      <field type="uint8_t" name="sensor_id">Sensor index.</field>
    </message>
    <message id="48003" name="RIG_SENSOR_CONFIG">
      <description>Force sensor configuration, sent at 1 Hz.</description>
      <field type="float" name="sample_rate_hz" units="Hz">Rate of RIG_FORCE_SAMPLE.</field>
      <field type="float" name="fz_range_n" units="N">Fz measuring range (+/-).</field>
      <field type="float" name="fz_resolution_n" units="N">Fz resolution (quantisation step).</field>
      <field type="float" name="fxy_range_n" units="N">Fx/Fy measuring range (+/-), 0 if not measured.</field>
      <field type="float" name="torque_range_nm" units="N.m">Torque measuring range (+/-), 0 if not measured.</field>
      <field type="float" name="filter_cutoff_hz" units="Hz">Sensor low-pass cut-off, 0 if unfiltered.</field>
      <field type="uint8_t" name="channels" enum="RIG_FT_CHANNEL" display="bitmask">Measured channels.</field>
      <field type="uint8_t" name="sensor_id">Sensor index.</field>
      <field type="char[24]" name="model">Sensor model, e.g. "ATI Nano17".</field>
    </message>
    <message id="48004" name="RIG_AXIS_CONFIG">
      <description>Drive limits and timing, sent at 1 Hz. Commands outside these limits are refused.</description>
      <field type="float" name="pos_min_m" units="m">Lower travel limit.</field>
      <field type="float" name="pos_max_m" units="m">Upper travel limit.</field>
      <field type="float" name="vel_max_mps" units="m/s">Largest velocity (and velocity limit) the drive accepts.</field>
      <field type="float" name="accel_max_mps2" units="m/s/s">Deceleration used on command timeout and stops.</field>
      <field type="float" name="force_max_n" units="N">Largest drive force (and force limit) the drive accepts.</field>
      <field type="float" name="state_rate_hz" units="Hz">Rate of RIG_AXIS_STATE.</field>
      <field type="uint16_t" name="command_timeout_ms" units="ms">Command timeout.</field>
      <field type="uint8_t" name="axis">Axis index.</field>
      <extensions/>
      <field type="float" name="vel_ramp_mps2" units="m/s/s">Rate limit of the drive's velocity setpoint (its ramp); a slave must not command faster changes; 0 = not reported.</field>
      <field type="uint16_t" name="commander_lease_ms" units="ms">Commander lease (dialect version 2): the commander keeps the drive while its commands stop for up to this long; after the command timeout the drive decelerates and holds, and the commander's next command is executed again; after the lease the drive is free. At least command_timeout_ms; 0 = not reported (a version 1 rig: the lease is the command timeout).</field>
    </message>
    <message id="48005" name="RIG_STATUS">
      <description>Rig status, faults and link-security counters; sent at 2 Hz, at once after a refused command, at once when the commander changes and (version 2) at once when the commander's stall begins or ends (commander_idle_ms passes command_timeout_ms).</description>
      <field type="uint64_t" name="time_usec" units="us">Rig's clock.</field>
      <field type="uint32_t" name="faults" enum="RIG_DRIVE_FAULT" display="bitmask">Active faults of all axes.</field>
      <field type="uint32_t" name="commands_accepted">Axis commands accepted since start.</field>
      <field type="uint32_t" name="commands_refused">Axis commands refused as outside the limits.</field>
      <field type="uint32_t" name="command_timeouts">Times the command timeout fired.</field>
      <field type="uint32_t" name="last_refused_seq">seq of the last refused command.</field>
      <field type="uint32_t" name="sig_unsigned_dropped">Frames dropped for lacking a signature (signing on).</field>
      <field type="uint32_t" name="sig_bad_dropped">Frames dropped for a wrong signature (wrong key or altered).</field>
      <field type="uint32_t" name="sig_replay_dropped">Frames dropped as replayed (signature timestamp not newer).</field>
      <field type="uint32_t" name="rx_errors">Undecodable frames: bad CRC, truncated, junk, other dialects.</field>
      <field type="uint8_t" name="signing">1 if the rig requires signed commands.</field>
      <extensions/>
      <field type="uint32_t" name="commands_refused_busy">Axis commands refused because another source commands the drive (one commander at a time).</field>
      <field type="uint32_t" name="commander_session">session_id of the source that commands the drive (0: none, or a sender without a session).</field>
      <field type="uint8_t" name="commander_system">MAVLink system id of the source that commands the drive; 0 = the drive is free.</field>
      <field type="uint8_t" name="commander_component">MAVLink component id of that source.</field>
      <field type="uint32_t" name="commands_lost">Axis commands missing by sequence number since start: gaps in RIG_AXIS_COMMAND.seq of each sender (system, component) among the commands that arrived and passed the signature check, e.g. dropped by a flooded link or socket buffer. A sender whose seq falls back (restarted) starts a new count base.</field>
      <field type="uint16_t" name="commander_idle_ms" units="ms">Dialect version 2: time on the rig's clock since the commander's last command, saturating at 65535; 0 when the drive is free. Above command_timeout_ms the commander is stalled (the drive holds on its timeout) and keeps the drive until commander_lease_ms.</field>
    </message>
  </messages>
</mavlink>
