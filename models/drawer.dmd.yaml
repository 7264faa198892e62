# drawer: a cabinet with a drawer on a prismatic joint, free on the table (pose
# randomised by the scenario).
directives:
- add_model:
    name: drawer
    file: package://lfd_drake/drawer.sdf
    default_free_body_pose:
      base:
        translation: [0.5, 0.0, 0.0]
        rotation: !Rpy { deg: [0.0, 0.0, 90.0] }
    default_joint_positions:
      drawer_slide: [0.0]
