# One chunk of a job's target path, in machine coordinates. All SI units.
# A chunk holds n segments as a polyline of n+1 vertices; the first vertex of chunk k+1
# equals the last vertex of chunk k, so the job's path is continuous across chunks.

std_msgs/Header header
string job_id
uint32 sequence              # chunk number within the job, counting from 0
string[] axis_names          # columns of `points`, e.g. [x, y, z, e]
float64[] points             # (n+1) x len(axis_names), row-major, m
float64[] feed_limit         # n: requested speed along the path, m/s (xyz length; e for e-only moves)
bool[] rapid                 # n: true for G0 moves (feed_limit is then the machine's rapid rate)
float32[] current_scale      # n: fraction [0, 1] of the available motor current the planner may use
float32[] didt_scale         # n: fraction [0, 1] of the available dI/dt the planner may use
float64[] dwell_s            # n: > 0: come to rest at the end of the segment and wait this long, s
uint32[] source_line         # n: 1-based line in the job file that produced the segment
bool end_of_job              # true on the job's last chunk: the path ends at rest here
