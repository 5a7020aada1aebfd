<?xml version="1.0"?>
<!--
  TFR dialect: thruster-failure-recovery HIL link between the satellite flight
  software (firmware in C or its Python twin) and the ground-station MPC.
  One source of truth: Python and C bindings are generated from this file at
  build time by `python -m protocol.codegen` (pymavlink mavgen, wire protocol 2.0).

  Conventions used by every field below:
  * All times are SIMULATION time (the plant owns the clock); time_us counts
    microseconds since the start of the run (sim t = 0).
  * Period index k: control period number, period k covers sim time
    [k*T, (k+1)*T) with T the control period (1 s default).
  * Thruster numbering: 6DOF 1..12 (thruster i+6 opposes i, pairs (i, i+6));
    3DOF 1..6 (pairs (1,4), (2,5), (3,6)). Bit (i-1) of a mask is thruster i.
  * State vector x[13] (float32), layout by vehicle:
      6DOF: [r_x r_y r_z] m, inertial frame; [v_x v_y v_z] m/s, inertial;
            [q1 q2 q3 q4] attitude quaternion, scalar last, rotation from the
            inertial to the body frame, unit norm; [w_x w_y w_z] rad/s, body.
      3DOF: [x y] m table frame; [vx vy] m/s table frame; theta rad (attitude
            about the table normal, (-pi, pi]); omega rad/s; x[6..12] = NaN.
    NaN in a used entry means "not estimated": a request carrying one is
    rejected by the ground (no MPC solve from an unknown state).
  * Unused array entries beyond the count fields are NaN (floats) or
    UINT16_MAX (uint16 on-times); receivers ignore them.
  * Commands (ground to satellite: TFR_TARGET_STATE, TFR_CONTROLLER_SELECT, TFR_FAILURE_MASK) carry a
    command_id, strictly increasing per ground station (16 k_send + n, so a restarted ground stays
    monotonic); the satellite applies every valid command at the next period boundary, in arrival
    order, and answers each with TFR_COMMAND_ACK. A refused command changes nothing.
  * Message ids 43700..43709 (telemetry, schedules) and 43720..43729 (commands) are above 255: MAVLink 2 only. Every frame is
    signed (key handling: protocol/__init__.py docstring); unsigned schedules are refused.
-->
<mavlink>
  <include>common.xml</include>
  <version>3</version>
  <dialect>0</dialect>
  <enums>
    <enum name="TFR_REQUEST_LIMITS">
      <description>Sizes and units of TFR_SCHEDULE_REQUEST every implementation uses (the C firmware's constants and protocol/messages.py come from these entries; protocol/codegen.py checks the array length). A separate enum from TFR_SCHEDULE_LIMITS because mavgen refuses equal values in one enum.</description>
      <entry value="48" name="TFR_REQUEST_ON_TIME_SLOTS"><description>Length of TFR_SCHEDULE_REQUEST.on_time: update_factor * n_thrusters must not exceed it.</description></entry>
      <entry value="10000" name="TFR_ON_TIME_UNITS_PER_S"><description>TFR_SCHEDULE_REQUEST.on_time units per second (0.1 ms units).</description></entry>
    </enum>
    <enum name="TFR_SCHEDULE_LIMITS">
      <description>Sizes of TFR_SCHEDULE and of the satellite's reassembly every implementation uses (as TFR_REQUEST_LIMITS).</description>
      <entry value="48" name="TFR_SCHEDULE_VALUES_PER_PART"><description>Length of TFR_SCHEDULE.u.</description></entry>
      <entry value="20" name="TFR_SCHEDULE_MAX_STEPS"><description>Largest TFR_SCHEDULE.n_steps a satellite accepts.</description></entry>
      <entry value="5" name="TFR_SCHEDULE_MAX_PARTS"><description>Largest TFR_SCHEDULE.part_count a satellite accepts.</description></entry>
      <entry value="8" name="TFR_SCHEDULE_MAX_PENDING"><description>Partial schedules a satellite keeps at once; a new id beyond that evicts the oldest as INCOMPLETE.</description></entry>
    </enum>
    <enum name="TFR_VEHICLE">
      <description>Vehicle type; selects the state-vector layout and thruster count.</description>
      <entry value="0" name="TFR_VEHICLE_UNKNOWN"><description>Not set; messages with this value are rejected.</description></entry>
      <entry value="1" name="TFR_VEHICLE_6DOF"><description>SPHERES 6DOF: 12 thrusters, 6 bilateral pairs, 13-element state.</description></entry>
      <entry value="2" name="TFR_VEHICLE_3DOF"><description>SPHERES 3DOF air table: 6 thrusters, 3 bilateral pairs, 6-element state.</description></entry>
    </enum>
    <enum name="TFR_CONTROL_LAYOUT">
      <description>Meaning of the per-step control values of a schedule.</description>
      <entry value="0" name="TFR_CONTROL_LAYOUT_THRUSTERS"><description>One value per thruster (12 or 6): average force over the period [N], range [0, u_max].</description></entry>
      <entry value="1" name="TFR_CONTROL_LAYOUT_PAIRS"><description>One value per bilateral pair (6 or 3): u_j = f_j - f_opposite [N], range [-u_max, u_max]; positive fires the lower-numbered thruster.</description></entry>
    </enum>
    <enum name="TFR_SOLVER_STATUS">
      <description>Outcome of the ground MPC solve that produced a schedule.</description>
      <entry value="0" name="TFR_SOLVER_OPTIMAL"><description>Converged within tolerances.</description></entry>
      <entry value="1" name="TFR_SOLVER_MAX_ITER"><description>Iteration limit; best feasible guess returned.</description></entry>
      <entry value="2" name="TFR_SOLVER_DEADLINE"><description>Deadline reached; best guess returned (stability guarantee lost, thesis 5.4).</description></entry>
      <entry value="3" name="TFR_SOLVER_INFEASIBLE"><description>No feasible point found; controls are a fallback.</description></entry>
      <entry value="4" name="TFR_SOLVER_NUMERICAL_ERROR"><description>Numerical failure; controls are a fallback.</description></entry>
    </enum>
    <enum name="TFR_SCHEDULE_RESULT">
      <description>Schedule ack (0) or nack reason code. Each nack is counted by the satellite.</description>
      <entry value="0" name="TFR_SCHEDULE_ACCEPTED"><description>Schedule accepted; it takes effect at k_start.</description></entry>
      <entry value="1" name="TFR_SCHEDULE_LATE"><description>k_start already passed (or starts in the current period) when the last part arrived.</description></entry>
      <entry value="2" name="TFR_SCHEDULE_INCOMPLETE"><description>Not all parts arrived before k_start.</description></entry>
      <entry value="3" name="TFR_SCHEDULE_MALFORMED"><description>Inconsistent counts or metadata between parts, bad layout or channel count.</description></entry>
      <entry value="4" name="TFR_SCHEDULE_NAN"><description>A used control value is NaN or infinite (a NaN cost is allowed: unknown).</description></entry>
      <entry value="5" name="TFR_SCHEDULE_OVERSIZE"><description>More steps, parts or values than the satellite buffer holds.</description></entry>
      <entry value="6" name="TFR_SCHEDULE_FAILED_THRUSTER"><description>Commands a thruster marked failed; detail = thruster number.</description></entry>
      <entry value="7" name="TFR_SCHEDULE_UNSIGNED"><description>Frame carried no signature.</description></entry>
      <entry value="8" name="TFR_SCHEDULE_BAD_SIGNATURE"><description>Signature did not verify with the link key.</description></entry>
      <entry value="9" name="TFR_SCHEDULE_REPLAY"><description>Signature timestamp not newer than the last one of that stream.</description></entry>
      <entry value="10" name="TFR_SCHEDULE_WRONG_VEHICLE"><description>Vehicle field does not match the satellite.</description></entry>
      <entry value="11" name="TFR_SCHEDULE_OUT_OF_RANGE"><description>A control value is outside its physical range; detail = step index + 1.</description></entry>
      <entry value="12" name="TFR_SCHEDULE_DUPLICATE"><description>Schedule id already accepted (duplicate delivery); harmless.</description></entry>
      <entry value="13" name="TFR_SCHEDULE_STALE"><description>Schedule id older than the newest accepted one.</description></entry>
    </enum>
    <enum name="TFR_SAT_MODE">
      <description>Satellite flight-software mode.</description>
      <entry value="0" name="TFR_SAT_MODE_BOOT"><description>Starting up, no thrusting.</description></entry>
      <entry value="1" name="TFR_SAT_MODE_IDLE"><description>Estimating, no thrusting.</description></entry>
      <entry value="2" name="TFR_SAT_MODE_MPC"><description>Executing ground schedules.</description></entry>
      <entry value="3" name="TFR_SAT_MODE_SAFE_NULL"><description>Safe mode, null thrust: link lost and schedule run out, or commanded (TFR_CONTROLLER_SAFE).</description></entry>
      <entry value="4" name="TFR_SAT_MODE_SAFE_FALLBACK"><description>Safe mode, on-board fallback controller: link lost and schedule run out, or commanded (TFR_CONTROLLER_SAFE).</description></entry>
      <entry value="5" name="TFR_SAT_MODE_LOCAL"><description>On-board controller (PD, piecewise), no ground schedules.</description></entry>
    </enum>
    <enum name="TFR_CONTROLLER">
      <description>Who computes the thruster commands. 0: the ground MPC (schedules); the others fly on board (satellite_fw/gnc, src/onboard.c).</description>
      <entry value="0" name="TFR_CONTROLLER_MPC"><description>Ground MPC: the satellite executes TFR_SCHEDULE (mode MPC, safe mode on link loss).</description></entry>
      <entry value="1" name="TFR_CONTROLLER_PD_MIX"><description>On-board PD + precomputed mixing matrix (failure-unaware SPHERES baseline, thesis ch. 6).</description></entry>
      <entry value="2" name="TFR_CONTROLLER_PD_PINV"><description>On-board PD + redistributed pseudoinverse (thesis 4.2.1).</description></entry>
      <entry value="3" name="TFR_CONTROLLER_PD_ACTIVE_SET"><description>On-board PD + active-set allocation, W = I (thesis 4.2.2).</description></entry>
      <entry value="4" name="TFR_CONTROLLER_PD_ACTIVE_SET_WEIGHTED"><description>On-board PD + active-set allocation, 0.95 torque / 0.05 force weights (thesis 6.1.2).</description></entry>
      <entry value="5" name="TFR_CONTROLLER_PIECEWISE"><description>On-board piecewise trajectory planner (rotate, rotate, translate, rotate, rotate) + PD + active set (thesis 4.3.1).</description></entry>
      <entry value="6" name="TFR_CONTROLLER_SAFE"><description>Commanded safe mode: no ground schedules; the satellite flies its configured safe-mode behaviour (null thrust, or PD + active set holding the pose at entry) until another controller is selected. Needs no target.</description></entry>
    </enum>
    <enum name="TFR_COMMAND_RESULT">
      <description>Command ack (0) or refusal reason. A refused command changes nothing.</description>
      <entry value="0" name="TFR_COMMAND_ACCEPTED"><description>Applied at period k_apply.</description></entry>
      <entry value="1" name="TFR_COMMAND_DUPLICATE"><description>command_id equals the last applied one (a retransmission); harmless, nothing changes.</description></entry>
      <entry value="2" name="TFR_COMMAND_STALE"><description>command_id older than the last applied one.</description></entry>
      <entry value="3" name="TFR_COMMAND_WRONG_VEHICLE"><description>vehicle field does not match the satellite.</description></entry>
      <entry value="4" name="TFR_COMMAND_UNKNOWN_CONTROLLER"><description>controller not in TFR_CONTROLLER; detail = the value.</description></entry>
      <entry value="5" name="TFR_COMMAND_NO_TARGET"><description>An on-board controller was selected before any target state.</description></entry>
      <entry value="6" name="TFR_COMMAND_NOT_PLANNABLE"><description>The piecewise planner cannot plan for this mask / target (too few pure-wrench axes, or goal attitude differs from the start attitude).</description></entry>
      <entry value="7" name="TFR_COMMAND_BAD_MASK"><description>Mask has bits at or above n_thrusters; detail = first such thruster number.</description></entry>
      <entry value="8" name="TFR_COMMAND_NAN"><description>A used state entry is NaN or infinite; detail = index + 1 (x_start: 13 + index + 1).</description></entry>
      <entry value="9" name="TFR_COMMAND_BAD_QUATERNION"><description>A 6DOF attitude quaternion is not unit norm (| |q| - 1 | > 1e-6); detail 1 goal, 2 start.</description></entry>
      <entry value="10" name="TFR_COMMAND_OUT_OF_RANGE"><description>A state entry is outside the workspace (|r| > 10 m, |v| > 1 m/s, |w| > 1 rad/s, 3DOF |theta| > pi); detail = index + 1 (x_start: 13 + index + 1).</description></entry>
    </enum>
    <enum name="TFR_THRUSTER_STATE">
      <description>Health of one thruster as known by the satellite.</description>
      <entry value="0" name="TFR_THRUSTER_UNKNOWN"><description>No information; entry unused (beyond n_thrusters).</description></entry>
      <entry value="1" name="TFR_THRUSTER_OK"><description>Nominal.</description></entry>
      <entry value="2" name="TFR_THRUSTER_FAILED_OFF"><description>Stuck closed: produces no thrust.</description></entry>
      <entry value="3" name="TFR_THRUSTER_FAILED_ON"><description>Stuck open: thrusts continuously.</description></entry>
      <entry value="4" name="TFR_THRUSTER_DEGRADED"><description>Reduced thrust; see thrust_factor.</description></entry>
      <entry value="5" name="TFR_THRUSTER_MISALIGNED"><description>Thrust direction off nominal.</description></entry>
    </enum>
  </enums>
  <messages>
    <message id="43700" name="TFR_STATE_ESTIMATE">
      <description>Satellite state estimate at the start of period k (satellite to ground, every period). Payload 72 bytes.</description>
      <field type="uint64_t" name="time_us" units="us">Sim time of the estimate, us since run start; range 0..2^64-1.</field>
      <field type="uint32_t" name="k">Period index of the estimate; range 0..2^32-1.</field>
      <field type="float[13]" name="x">State vector (layout and units in the dialect header comment: 6DOF r m, v m/s inertial, q scalar-last, w rad/s body; 3DOF x y m, vx vy m/s, theta rad, omega rad/s, rest NaN). NaN in a used entry: not estimated.</field>
      <field type="float" name="propellant">Propellant left as a fraction of one tank, 0..1; NaN: unknown.</field>
      <field type="uint16_t" name="failure_mask" display="bitmask">Thrusters the satellite marks failed, bit i-1 = thruster i; bits above n_thrusters are zero.</field>
      <field type="uint8_t" name="vehicle" enum="TFR_VEHICLE">Vehicle type (state layout).</field>
      <field type="uint8_t" name="mode" enum="TFR_SAT_MODE">Satellite mode.</field>
    </message>
    <message id="43701" name="TFR_SCHEDULE_REQUEST">
      <description>Request for a new schedule (satellite to ground, every c periods, thesis 5.3): the state at period k and the on-times the satellite has already committed for periods k..k+c-1, which the ground uses to propagate the state to k+c, and the filter's disturbance estimate (extension fields). Payload 182 bytes.</description>
      <field type="uint64_t" name="time_us" units="us">Sim time of the state estimate, us since run start.</field>
      <field type="uint32_t" name="k">Period index of the state; the answer must start at k + update_factor.</field>
      <field type="float[13]" name="x">State vector at period k, layout as TFR_STATE_ESTIMATE.x. NaN in a used entry: not estimated (ground refuses to solve).</field>
      <field type="uint16_t[48]" name="on_time" units="ds">Committed valve on-times in units of 0.1 ms (100 us), period-major: on_time[i*n_thrusters + j] is thruster j+1 in period k+i, i in 0..update_factor-1; range 0..window (2000 for 200 ms); UINT16_MAX: unused entry. These are the clamped, quantised on-times the valves will execute.</field>
      <field type="uint16_t" name="failure_mask" display="bitmask">Thrusters marked failed, bit i-1 = thruster i.</field>
      <field type="uint8_t" name="vehicle" enum="TFR_VEHICLE">Vehicle type.</field>
      <field type="uint8_t" name="update_factor">Update factor c: number of periods covered by on_time; 0..48/n_thrusters (4 for 6DOF, 8 for 3DOF).</field>
      <field type="uint8_t" name="n_thrusters">Thrusters per period in on_time: 12 (6DOF) or 6 (3DOF).</field>
      <field type="uint8_t" name="mode" enum="TFR_SAT_MODE">Satellite mode.</field>
      <extensions/>
      <field type="float[3]" name="disturbance" units="m/s/s">The on-board filter's estimate of a constant inertial disturbance acceleration (3DOF: the table slope; axes x, y, [z]), which the ground's MPC models as a known force (offset-free MPC). 0 in every entry (or absent): none estimated.</field>
      <field type="float" name="disturbance_sigma" units="m/s/s">1-sigma of each axis of disturbance (the filter's covariance); 0 or absent: no disturbance state, the ground ignores disturbance.</field>
    </message>
    <message id="43702" name="TFR_SCHEDULE">
      <description>One part of a thruster schedule (ground to satellite). A schedule is n_steps piecewise-constant control steps of step_periods periods each, starting at period k_start (= request k + c). Values are step-major: step s, channel j is u[(s - first_step)*n_channels + j] for s in first_step..first_step+steps_in_part-1, with steps_in_part = min(48 / n_channels, n_steps - first_step); the rest NaN. A schedule with more than 48 values is split into part_count parts (part_index 0..part_count-1) that repeat all metadata; the satellite uses it only when every part arrived, identical metadata, before k_start. Payload 231 bytes.</description>
      <field type="uint64_t" name="time_us" units="us">Sim time at which the schedule was produced, us since run start.</field>
      <field type="uint32_t" name="schedule_id">Schedule id, strictly increasing per ground-station run, 1..2^32-1 (0 invalid).</field>
      <field type="uint32_t" name="k_start">First period of step 0 (k + c of the answered request).</field>
      <field type="uint32_t" name="request_k">Period index k of the request answered (k_start - request_k = c).</field>
      <field type="float" name="cost">Objective value of the solution (dimensionless, weights of the MPC problem); NaN: unknown (accepted).</field>
      <field type="float" name="solve_ms" units="ms">Wall-clock solve duration, ms (diagnostic only, not a timestamp); NaN: unknown.</field>
      <field type="float[48]" name="u" units="N">Control values, average force over each period of the step [N], layout per `layout`; used entries finite, thruster layout in [0, u_max], pair layout in [-u_max, u_max]; unused entries NaN.</field>
      <field type="uint16_t" name="iterations">SQP iterations of the solve.</field>
      <field type="uint8_t" name="step_periods">Periods per control step, 1..255 (thesis 6DOF MPC: 4).</field>
      <field type="uint8_t" name="n_steps">Total steps in the schedule, 1..20 (thesis 6DOF MPC: p = 5).</field>
      <field type="uint8_t" name="first_step">Index of the first step carried by this part.</field>
      <field type="uint8_t" name="part_index">Index of this part, 0..part_count-1.</field>
      <field type="uint8_t" name="part_count">Number of parts of this schedule, 1..5.</field>
      <field type="uint8_t" name="n_channels">Values per step: 12/6 thrusters or 6/3 pairs (6DOF/3DOF).</field>
      <field type="uint8_t" name="layout" enum="TFR_CONTROL_LAYOUT">Meaning of u.</field>
      <field type="uint8_t" name="vehicle" enum="TFR_VEHICLE">Vehicle the schedule was solved for.</field>
      <field type="uint8_t" name="solver_status" enum="TFR_SOLVER_STATUS">Solver outcome.</field>
    </message>
    <message id="43703" name="TFR_SCHEDULE_ACK">
      <description>Satellite verdict on a schedule (satellite to ground), once per schedule id (and for each rejected frame that claimed to carry one). Payload 27 bytes.</description>
      <field type="uint64_t" name="time_us" units="us">Sim time of the verdict, us since run start.</field>
      <field type="uint32_t" name="schedule_id">Schedule id judged; 0 when the frame could not be attributed (unsigned, bad signature).</field>
      <field type="uint32_t" name="k_start">k_start of the judged schedule (0 if unknown).</field>
      <field type="uint32_t" name="k_now">Satellite period index at the verdict.</field>
      <field type="uint32_t" name="rejected_total">Schedules and schedule frames rejected so far by the satellite (all reasons).</field>
      <field type="uint8_t" name="result" enum="TFR_SCHEDULE_RESULT">0 accepted, otherwise the nack reason.</field>
      <field type="uint8_t" name="parts_received">Parts of this schedule received when judged.</field>
      <field type="uint8_t" name="detail">Reason detail: thruster number (FAILED_THRUSTER), step index + 1 (OUT_OF_RANGE), 0 otherwise.</field>
    </message>
    <message id="43704" name="TFR_THRUSTER_HEALTH">
      <description>Thruster health and failure status (satellite to ground, on change and every 10 periods): the plant's valve status, the operator's mask and the on-board FDI's isolations (stuck-off, stuck-on). Entries beyond n_thrusters: NaN / 0. Payload 233 bytes.</description>
      <field type="uint64_t" name="time_us" units="us">Sim time, us since run start.</field>
      <field type="uint32_t" name="k">Period index.</field>
      <field type="float[12]" name="thrust_factor">Estimated thrust as a fraction of nominal, 0..1.5; NaN: not estimated.</field>
      <field type="float[12]" name="on_time_total" units="s">Accumulated valve on-time per thruster since run start [s]; NaN: unused entry.</field>
      <field type="uint32_t[12]" name="fire_count">Valve openings per thruster since run start.</field>
      <field type="uint16_t" name="failed_mask" display="bitmask">Thrusters marked failed (any failure state), bit i-1 = thruster i.</field>
      <field type="uint16_t" name="valve_open_mask" display="bitmask">Valves open at time_us (from the plant's valve status), bit i-1 = thruster i.</field>
      <field type="uint8_t[12]" name="state" enum="TFR_THRUSTER_STATE">Health per thruster (index i-1 = thruster i).</field>
      <field type="uint8_t" name="n_thrusters">Thrusters of the vehicle: 12 (6DOF) or 6 (3DOF).</field>
      <field type="uint8_t[12]" name="confidence">On-board FDI isolation confidence per thruster: the log-likelihood margin of the declared hypothesis over nominal and every other hypothesis, in nats, rounded and saturated at 255; 0: not isolated by the FDI.</field>
      <field type="uint32_t[12]" name="isolated_ms" units="ms">Sim time the FDI isolated the thruster, ms since run start; 4294967295 (UINT32_MAX): not isolated by the FDI.</field>
    </message>
    <message id="43720" name="TFR_TARGET_STATE">
      <description>Maneuver for the on-board controllers (ground to satellite): the goal state the PD laws hold and the piecewise planner reaches, and the start state the piecewise plan starts from (thesis 4.3.1). Applied at the next period boundary; acked with TFR_COMMAND_ACK. Payload 221 bytes.</description>
      <field type="uint64_t" name="time_us" units="us">Sim time of the command, us since run start.</field>
      <field type="uint32_t" name="command_id">Command id, strictly increasing per ground station (1..2^32-1).</field>
      <field type="double[13]" name="x_goal">Goal state, layout as TFR_STATE_ESTIMATE.x (double: the Python and C controllers see the same reference); 3DOF entries 6..12 ignored.</field>
      <field type="double[13]" name="x_start">Start state of the maneuver (the piecewise plan's origin), same layout; PD ignores it.</field>
      <field type="uint8_t" name="vehicle" enum="TFR_VEHICLE">Vehicle the target is meant for.</field>
    </message>
    <message id="43721" name="TFR_CONTROLLER_SELECT">
      <description>Select the controller (ground to satellite); on-board ones need a target first. Applied at the next period boundary (a fresh controller, built for the known failure mask); acked with TFR_COMMAND_ACK. Payload 14 bytes.</description>
      <field type="uint64_t" name="time_us" units="us">Sim time of the command, us since run start.</field>
      <field type="uint32_t" name="command_id">Command id, strictly increasing per ground station.</field>
      <field type="uint8_t" name="controller" enum="TFR_CONTROLLER">Controller to fly.</field>
      <field type="uint8_t" name="vehicle" enum="TFR_VEHICLE">Vehicle the command is meant for.</field>
    </message>
    <message id="43722" name="TFR_FAILURE_MASK">
      <description>Failures known by the operator (ground to satellite): the satellite's known mask becomes this mask OR the failures it detected itself (which a command cannot clear). Applied at the next period boundary; the on-board controller is rebuilt for it. Acked with TFR_COMMAND_ACK. Payload 15 bytes.</description>
      <field type="uint64_t" name="time_us" units="us">Sim time of the command, us since run start.</field>
      <field type="uint32_t" name="command_id">Command id, strictly increasing per ground station.</field>
      <field type="uint16_t" name="failure_mask" display="bitmask">Known-failed thrusters, bit i-1 = thruster i; bits at or above n_thrusters are refused.</field>
      <field type="uint8_t" name="vehicle" enum="TFR_VEHICLE">Vehicle the command is meant for.</field>
    </message>
    <message id="43723" name="TFR_COMMAND_ACK">
      <description>Satellite verdict on a command (satellite to ground), one per received command frame. Payload 25 bytes.</description>
      <field type="uint64_t" name="time_us" units="us">Sim time of the verdict, us since run start.</field>
      <field type="uint32_t" name="command_id">Command id judged.</field>
      <field type="uint32_t" name="command">Message id of the judged command (43720..43722).</field>
      <field type="uint32_t" name="k_apply">Period at which an accepted command took effect (the satellite's period at the verdict otherwise).</field>
      <field type="uint16_t" name="failure_mask" display="bitmask">Known-failed mask after the verdict.</field>
      <field type="uint8_t" name="result" enum="TFR_COMMAND_RESULT">0 accepted, otherwise the refusal reason.</field>
      <field type="uint8_t" name="detail">Reason detail (see TFR_COMMAND_RESULT), 0 otherwise.</field>
      <field type="uint8_t" name="controller" enum="TFR_CONTROLLER">Controller flying after the verdict.</field>
    </message>
  </messages>
</mavlink>
