# State of the current job, published latched by gcode_ingest and on every change.

uint8 IDLE=0
uint8 LOADED=1
uint8 RUNNING=2
uint8 DONE=3
uint8 FAILED=4

std_msgs/Header header
string job_id
string source                # file path or topic the job came from
uint8 state
string reason                # why FAILED; empty otherwise
float32 progress             # fraction [0, 1] of the job's segments executed
uint32 current_line          # source line being executed
uint32 total_lines
float64 path_length_m        # whole job, rapids included, arcs as linearised
string[] errors              # every validation error, "file:line:column: message"
