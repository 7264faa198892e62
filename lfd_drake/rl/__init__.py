"""Policy improvement in Drake with the learned goal model (thesis chapter 7).

The modules, from the bottom up:

- :mod:`~lfd_drake.rl.systems`: the goal monitor and the reward as Drake systems
  (``LatentEncoder``, ``HmmMonitor``, ``HmmReward``, ``AddGoalMonitor``);
- :mod:`~lfd_drake.rl.trajectory_sources`: the learned policies as sources of
  ``panda.X_WE_desired`` (``DmpTrajectorySource``, ``KeyframeTrajectorySource``);
- :mod:`~lfd_drake.rl.actions`: demonstrations' actions and the action models
  fitted to them (``ActionDemo``, ``FitActionModel``, the imperfect teacher);
- :mod:`~lfd_drake.rl.goal`: the goal model and reward from positive
  demonstrations (``TrainGoalModel``);
- :mod:`~lfd_drake.rl.rollout`: one execution in Drake judged by perception
  (``RolloutDiagram``, ``RolloutSpec``, ``RolloutResult``);
- :mod:`~lfd_drake.rl.search`: the policy search's schedule, state file and report
  (``RlConfig``, ``RunPolicySearch``).

The names below are importable from here.
"""

from lfd_drake.rl.actions import (
    IMPERFECT_SWEEP_TO,
    IMPERFECT_SWEEP_TO_KEYFRAME,
    ActionDemo,
    ActionDemosFromDataset,
    ActionModel,
    FitActionModel,
    ImperfectTeacherStyle,
    LoadActionDemos,
    RecordActionDemos,
    SaveActionDemos,
    start_opening,
)
from lfd_drake.rl.goal import TrainGoalModel
from lfd_drake.rl.rollout import (
    EARLY_STOP_FRAMES,
    KEYFRAME_RETURNS,
    RolloutDiagram,
    RolloutJob,
    RolloutOverrides,
    RolloutResult,
    RolloutSpec,
)
from lfd_drake.rl.search import (
    FAILED_RETURN,
    STATE_FILE,
    STATE_VERSION,
    RlConfig,
    RunPolicySearch,
    return_auc,
)
from lfd_drake.rl.systems import (
    DEFAULT_PERIOD,
    SAMPLE_DELAY,
    AddGoalMonitor,
    HmmMonitor,
    HmmReward,
    LatentEncoder,
)
from lfd_drake.rl.trajectory_sources import (
    DEFAULT_PATH_DT,
    DmpTrajectorySource,
    KeyframeTrajectorySource,
    ObjectFrameRollout,
)

__all__ = [
    "DEFAULT_PATH_DT",
    "DEFAULT_PERIOD",
    "EARLY_STOP_FRAMES",
    "FAILED_RETURN",
    "IMPERFECT_SWEEP_TO",
    "IMPERFECT_SWEEP_TO_KEYFRAME",
    "KEYFRAME_RETURNS",
    "SAMPLE_DELAY",
    "STATE_FILE",
    "STATE_VERSION",
    "ActionDemo",
    "ActionDemosFromDataset",
    "ActionModel",
    "AddGoalMonitor",
    "DmpTrajectorySource",
    "FitActionModel",
    "HmmMonitor",
    "HmmReward",
    "ImperfectTeacherStyle",
    "KeyframeTrajectorySource",
    "LatentEncoder",
    "LoadActionDemos",
    "ObjectFrameRollout",
    "RecordActionDemos",
    "RlConfig",
    "RolloutDiagram",
    "RolloutJob",
    "RolloutOverrides",
    "RolloutResult",
    "RolloutSpec",
    "RunPolicySearch",
    "return_auc",
    "SaveActionDemos",
    "TrainGoalModel",
    "start_opening",
]
