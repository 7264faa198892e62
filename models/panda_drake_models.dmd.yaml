# Drake's own Panda from the remote package drake_models (needs network on first
# use). Same model instance, joint and frame names as panda.dmd.yaml.
directives:
- add_model:
    name: panda
    file: package://drake_models/franka_description/urdf/panda_arm_hand.urdf
    default_joint_positions:
      panda_joint1: [0.0]
      panda_joint2: [-0.785398]
      panda_joint3: [0.0]
      panda_joint4: [-2.356194]
      panda_joint5: [0.0]
      panda_joint6: [1.570796]
      panda_joint7: [0.785398]
- add_weld:
    parent: world
    child: panda::panda_link0
