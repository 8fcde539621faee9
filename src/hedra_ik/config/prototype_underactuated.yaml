# The prototype driven as built: only a0 a1 a2 move, every passive cable keeps its as-built
# rest length, and the IK is the forward-statics one (hedra_ik.underactuated).
#   hedra-ik solve --profile src/hedra_ik/config/prototype_underactuated.yaml --position ...
#   ros2 run hedra_ik ik_node --ros-args -p profile:=<this file>
# (equivalently: --set ik=underactuated on the built-in prototype)
base: prototype
name: prototype
ik: underactuated
