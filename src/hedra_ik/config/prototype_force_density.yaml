# The prototype with the paper's force-density IK (every cable's rest length set, as in the
# NTRT simulation) instead of its default, the underactuated forward-statics IK.  The real
# robot can only change a0 a1 a2; its passive cables keep their as-built lengths, so a
# force-density solution is held only where the two agree (the reference pose).  For
# comparisons and benchmarks of the QP:
#   hedra-ik solve --profile src/hedra_ik/config/prototype_force_density.yaml --position ...
#   ros2 run hedra_ik ik_node --ros-args -p profile:=<installed share/hedra_ik/config/this>
# (equivalently: --set ik=force_density on the built-in prototype)
base: prototype
name: prototype
ik: force_density
