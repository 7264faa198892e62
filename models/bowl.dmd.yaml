# bowl: a rigid round bowl, free on the table (pose randomised by the scenario).
directives:
- add_model:
    name: bowl
    file: package://lfd_drake/bowl.sdf
    default_free_body_pose:
      base:
        translation: [0.5, 0.0, 0.0]
