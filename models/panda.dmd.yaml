# The Franka Panda arm with hand, converted offline from example-robot-data
# (lfd_drake.sim.panda.ensure_panda_model registers package://lfd_drake_panda).
directives:
- add_model:
    name: panda
    file: package://lfd_drake_panda/panda_arm_hand.urdf
    default_joint_positions:
      panda_joint1: [0.0]
      panda_joint2: [-0.785398]
      panda_joint3: [0.0]
      panda_joint4: [-2.356194]
      panda_joint5: [0.0]
      panda_joint6: [1.570796]
      panda_joint7: [0.785398]
      panda_finger_joint1: [0.0]
      panda_finger_joint2: [0.0]
- add_weld:
    parent: world
    child: panda::panda_link0
