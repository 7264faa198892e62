# The Pour skill's tool and its contents: a ladle welded to the Panda's hand at the
# tool centre point. Its grip frame G is the end-effector frame E turned -90 deg about
# E's y: the handle (G's x) points out of the fingers along E's z, the cup opens
# toward -E's x, so turning the hand about its own z (joint 7) tips the cup. The pasta
# pieces are free bodies that lfd_drake.sim.pour.PlacePieces puts in the cup.
directives:
- add_model:
    name: ladle
    file: package://lfd_drake/ladle.sdf
- add_weld:
    parent: panda::panda_hand
    child: ladle::ladle
    X_PC:
      translation: [0.0, 0.0, 0.1034]
      rotation: !Rpy { deg: [0.0, -90.0, 0.0] }
- add_model:
    name: pasta
    file: package://lfd_drake/pasta.sdf
