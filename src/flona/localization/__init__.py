"""The F3Loc-style localizer: floor-plan depth of image columns, ray-cast tables, matching and filtering.

The rollout pose source built on it (``pose.name=localizer``) is the evaluation layer's,
``flona.evaluation.localizer_pose``: imports run from evaluation to localization, never back.
"""

from flona.localization.checkpoint import TableSpec, TrainedLocalizer, load_localizer
from flona.localization.dataset import LocalizerDataModule, LocalizerFrames
from flona.localization.depth import DepthBins, column_angles, floorplan_depths
from flona.localization.evaluation import evaluate_localizer, evaluate_localizer_from_config
from flona.localization.filter import HistogramFilter, TableMatcher, relative_motion
from flona.localization.metrics import pose_errors, recall, sequential_success
from flona.localization.module import F3LocLocalizer
from flona.localization.network import ColumnDepthNet
from flona.planning.raycast import RayCaster
from flona.localization.table import RayTable, build_table, load_or_build_table

__all__ = ["ColumnDepthNet", "DepthBins", "F3LocLocalizer", "HistogramFilter", "LocalizerDataModule",
           "LocalizerFrames", "RayCaster", "RayTable", "TableMatcher", "TableSpec", "TrainedLocalizer", "build_table",
           "column_angles", "evaluate_localizer", "evaluate_localizer_from_config", "floorplan_depths",
           "load_localizer", "load_or_build_table", "pose_errors", "recall", "relative_motion", "sequential_success"]
