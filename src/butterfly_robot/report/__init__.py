"""The report: the whole study, its figures (matplotlib), the HTML page and animations."""

from butterfly_robot.report.animation import animation_data, write_animation
from butterfly_robot.report.figures import FIGURES
from butterfly_robot.report.reproduce import ReproduceResult, reproduce, summary_of
from butterfly_robot.report.study import STEPS, Study, run_study

__all__ = [
    "FIGURES",
    "STEPS",
    "ReproduceResult",
    "Study",
    "animation_data",
    "reproduce",
    "run_study",
    "summary_of",
    "write_animation",
]
