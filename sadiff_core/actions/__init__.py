"""From a lifted object motion to an executed robot motion: geometry, primitives, retiming, replay."""

from sadiff_core.actions.execute import ExecutionResult, execute
from sadiff_core.actions.geometry import GeometryError, ObjectGeometry
from sadiff_core.actions.primitives import ActionConfig, MotionPlan, plan_motion
from sadiff_core.actions.recorder import MotionRecorder

__all__ = ["ActionConfig", "ExecutionResult", "GeometryError", "MotionPlan", "MotionRecorder", "ObjectGeometry",
           "execute", "plan_motion"]
