# State of the current job, published latched by gcode_ingest and on every change.
#
# LOADED -> RUNNING <-> PAUSED; RUNNING/PAUSED -> STOPPING -> CANCELLED (cancel) or FAILED (a
# fault); RUNNING -> DONE. In STOPPING the planner brings the machine to rest on its path; the
# setpoints of that stop are still the job's. Setpoints of a FAILED or CANCELLED job are dropped
# by the planner and refused by the bridges.

uint8 IDLE=0
uint8 LOADED=1               # validated and queued, not started
uint8 RUNNING=2
uint8 DONE=3
uint8 FAILED=4
uint8 PAUSED=5               # feed hold: at rest on the path (or coming to rest), position held
uint8 STOPPING=6             # halting on the path, then CANCELLED or FAILED
uint8 CANCELLED=7

std_msgs/Header header
string job_id
string source                # file path or topic the job came from
uint8 state
string reason                # why FAILED, STOPPING or CANCELLED; empty otherwise
string fault                 # the node or motor whose fault stops the job ('' for none)
float32 progress             # fraction [0, 1] of the job's segments executed
uint32 current_line          # source line being executed
uint32 total_lines
float64 path_length_m        # whole job, rapids included, arcs as linearised
float32 feed_override        # factor on the job's feeds the planners apply to what they plan next, [0, 2]
string[] errors              # every validation error, "file:line:column: message"
