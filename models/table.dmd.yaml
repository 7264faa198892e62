# The table; its top is the plane z = 0 of the world, the Panda stands on it.
directives:
- add_model:
    name: table
    file: package://lfd_drake/table.sdf
- add_weld:
    parent: world
    child: table::top
    X_PC:
      translation: [0.35, 0.0, 0.0]
