# Planner health and job execution progress, published every planning cycle.

std_msgs/Header header
string planner               # trapezoid | optimizer
uint32 model_version         # ModelParams.version of the machine model the setpoints are planned with
string job_id
float64 solve_time_s         # wall time of the last planning cycle, s
float64 cost                 # optimizer cost (trapezoid: 0)
float64 constraint_violation # worst required/available current ratio above 1 (0 when within limits)
uint32 fallbacks             # planning windows of this job shipped as the conservative plan instead of the
                             # solver's (a solve that diverged, was not finite or broke the hard model)
string last_fallback         # why the last one was (empty: none)
float32 horizon_fill         # fraction [0, 1] of the planner buffer that holds segments
float64 planned_time_s       # job time covered by setpoints published so far, s
float64 executed_time_s      # job time whose setpoints are now past due, s
float64 lead_s               # how far ahead of its start time the last chunk went out, s
uint32 buffered_segments     # segments received but not yet turned into setpoints
int64 last_trajectory_sequence  # newest TargetTrajectory chunk taken in (-1: none); ingest flow control
uint32 setpoint_chunks       # SetpointChunk messages published in this job
uint32 executing_line        # source line of the setpoint due now
uint32 underruns             # times the planner had to stop because the path did not arrive in time
bool job_finished            # every setpoint of the job is past due: the job is complete
string error                 # non-empty: the planner failed the job, and why
float64 current_margin       # fraction of the drivers' current the plan keeps within (limits.model_margin,
                             # or what the planner's margin_rule makes of the model's fit error)
