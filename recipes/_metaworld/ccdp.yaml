# The shipped CCDP on a Meta-World task: ccdp_set.yaml plus candidate chunks, as on the paper tasks — after a
# failure 8 chunks per scene, those whose last waypoint (the task's model of where a chunk ends) lies within δ_z
# of a recorded failure dropped, the one the composed graph finds most likely kept.

method: ccdp
candidates: {count: 8, keep: likely, expert: graph}
