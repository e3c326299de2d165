"""From a lifted object motion to an executed robot motion: geometry, primitives, retiming
(the simulator replays the result: :func:`scenes.execute.execute`)."""

from sadiff_core.actions.geometry import GeometryError, ObjectGeometry
from sadiff_core.actions.primitives import ActionConfig, MotionPlan, plan_motion
from sadiff_core.actions.recorder import MotionRecorder

__all__ = ["ActionConfig", "GeometryError", "MotionPlan", "MotionRecorder", "ObjectGeometry", "plan_motion"]
