"""The study of issue 7: every configuration of SPEC §8 over seeds, the baselines, the social metrics, the
figures, and the RESULTS.md sections, resumable step by step.

    from gj_warp.study import quick_size, run_study
    run_study(quick_size().replace(out="runs/study-quick"))

Modules: config (StudyConfig and its sizes), plan (the steps), training and evaluation (what a step does),
runner (markers, skipping, the time budget), aggregate (mean ± std over seeds), figures, report.
"""

from gj_warp.study.config import THESIS_CONFIGS, StudyConfig, full_size, quick_size, study_size, tiny_size
from gj_warp.study.runner import RunOutcome, run_study

__all__ = ["THESIS_CONFIGS", "RunOutcome", "StudyConfig", "full_size", "quick_size", "run_study", "study_size",
           "tiny_size"]
