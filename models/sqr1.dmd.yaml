# sqr1: a hinged-lid box, free on the table (pose randomised by the scenario).
directives:
- add_model:
    name: sqr1
    file: package://lfd_drake/sqr1.sdf
    default_free_body_pose:
      base:
        translation: [0.5, 0.0, 0.0]
        rotation: !Rpy { deg: [0.0, 0.0, 90.0] }
    default_joint_positions:
      lid_hinge: [0.0]
