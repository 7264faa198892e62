# The standard benchmark dataset: the shape of the thesis's Table 5.1 for the
# objects this project has (box1, box2, oct1, sqr1, drawer, and the Pour skill on the
# bowl and the open oct1).
# Build it with
#
#   lfd-drake dataset build datasets/standard.yaml --out data/standard --jobs 2
#
# Re-running resumes (demos already on disk are skipped). Near-misses are used only
# for evaluation. Each set's teachers are drawn from the four styles (careful,
# hesitant, quick, sloppy); `seed` seeds every teacher, object pose and noise draw.
seed: 0
sets:
- {object: box1, skill: close, mode: keyframe, positives: 40, near_misses: 40, teachers: 4}
- {object: box1, skill: open, mode: keyframe, positives: 40, near_misses: 40, teachers: 4}
- {object: box2, skill: close, mode: keyframe, positives: 40, near_misses: 40, teachers: 3}
- {object: box2, skill: open, mode: keyframe, positives: 40, near_misses: 40, teachers: 3}
- {object: box1, skill: close, mode: continuous, positives: 50, near_misses: 50, teachers: 3}
- {object: box1, skill: open, mode: continuous, positives: 50, near_misses: 50, teachers: 3}
- {object: box2, skill: close, mode: continuous, positives: 30, near_misses: 30, teachers: 2}
- {object: box2, skill: open, mode: continuous, positives: 30, near_misses: 30, teachers: 2}
- {object: oct1, skill: close, mode: keyframe, positives: 30, near_misses: 30, teachers: 3}
- {object: oct1, skill: open, mode: keyframe, positives: 30, near_misses: 30, teachers: 3}
- {object: sqr1, skill: close, mode: keyframe, positives: 30, near_misses: 30, teachers: 3}
- {object: sqr1, skill: open, mode: keyframe, positives: 30, near_misses: 30, teachers: 3}
- {object: drawer, skill: close, mode: keyframe, positives: 20, near_misses: 20, teachers: 2}
- {object: drawer, skill: open, mode: keyframe, positives: 20, near_misses: 20, teachers: 2}
- {object: bowl, skill: pour, mode: keyframe, positives: 30, near_misses: 30, teachers: 3}
- {object: oct1, skill: pour, mode: keyframe, positives: 30, near_misses: 30, teachers: 3}
