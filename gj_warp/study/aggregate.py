"""From the evaluation markers to the study's numbers: mean ± std over seeds, relative performance.

Std is the sample standard deviation over seeds (ddof = 1): with 3 seeds it estimates the spread of
another seed's result. A metric that a seed did not produce (time to join and gap balance exist only for
successful episodes) is left out of that metric's mean, and the table says over how many seeds it is.

Relative performance (SPEC §9) of a seed: 100·(R − R_random)/(R̄_ref − R_random), with R the seed's mean
return, R_random the random baseline's on the same group size and evaluation episodes, and R̄_ref the
mean over seeds of the reference configuration (Vector+LSTM, the thesis' 100 %; vector-ff where a group
did not train it). The reference itself therefore averages 100 %, with the spread of its own seeds.
The scale means something only when the reference clearly beats random (``reference_caveat``): with a
denominator inside the seeds' noise, an untrained policy can score 1000 %.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from gj_warp.evaluation import relative_performance
from gj_warp.study.config import StudyConfig
from gj_warp.study.plan import BASELINE_POLICIES, Group, baseline_key, eval_key, groups
from gj_warp.study.markers import read_marker

METRICS = (
    ("mean_return", "return"),
    ("relative_performance", "rel. perf. (%)"),
    ("success_rate", "success"),
    ("time_to_join_s", "time to join (s)"),
    ("path_length_m", "path (m)"),
    ("intrusion_steps", "intrusion steps"),
    ("human_displacement_m", "human displacement (m)"),
    ("gap_balance", "gap balance"),
)
"""(key of an evaluation row, column title), in table order."""

ORIGINAL_EARLY = {"random": 0.0, "vector-lstm": 100.0, "camera-saev-lstm": 56.5, "camera-convae-lstm": 63.7}
"""The original's early relative performances (SPEC §9; probably the v0.1a reward): random −1.18 (0 %),
Vector+LSTM 0.88 (100 %), CameraOnly+SAEV+LSTM −0.014 (56.5 %), CameraOnly+ConvAE+LSTM 0.133 (63.7 %)."""


@dataclass(frozen=True)
class MeanStd:
    """Mean and sample std of the values a metric took over seeds (n = how many seeds had a value)."""

    mean: float
    std: float
    n: int

    def format(self, digits: int = 3) -> str:
        """'m ± s' (m alone for one value, 'n/a' for none), ``digits`` significant digits."""
        if self.n == 0:
            return "n/a"
        text = f"{self.mean:.{digits}g}"
        return text if self.n == 1 else f"{text} ± {self.std:.{digits}g}"


def mean_std(values) -> MeanStd:
    """Mean and sample std (ddof = 1) of the finite values; NaN and None are left out."""
    finite = [float(v) for v in values if v is not None and math.isfinite(float(v))]
    n = len(finite)
    if n == 0:
        return MeanStd(math.nan, math.nan, 0)
    mean = sum(finite) / n
    std = math.sqrt(sum((v - mean) ** 2 for v in finite) / (n - 1)) if n > 1 else math.nan
    return MeanStd(mean, std, n)


@dataclass
class ConfigSummary:
    """One configuration (or baseline) of a group: its per-seed rows and the metrics over seeds."""

    name: str
    seeds: int
    planned: int
    rows: list[dict] = field(default_factory=list)
    metrics: dict[str, MeanStd] = field(default_factory=dict)
    baseline: bool = False


def per_seed_relative(returns: list[float], random_return: float, reference_returns: list[float]) -> list[float]:
    """Relative performance of each seed's return against the random return and the reference's mean return."""
    reference = mean_std(reference_returns)
    if reference.n == 0 or random_return is None or not math.isfinite(random_return):
        return [math.nan] * len(returns)
    return [relative_performance(r, random_return, reference.mean) for r in returns]


def reference_caveat(reference: MeanStd, random_return: float) -> str:
    """Why relative performance means nothing for this reference ('' when it means something).

    It means something when the reference's mean return over seeds is above random's by more than twice the
    standard error of that mean (2·std/√n; with one seed, above at all): otherwise the denominator
    R̄_ref − R_random could as well be zero or negative, and every ratio over it is noise."""
    if reference.n == 0 or random_return is None or not math.isfinite(random_return):
        return "there is no reference return or no random return yet"
    margin = reference.mean - random_return
    noise = 2.0 * reference.std / math.sqrt(reference.n) if reference.n > 1 else 0.0
    if margin <= noise:
        spread = f" over {reference.n} seeds, 2 standard errors: {noise:.3g}" if reference.n > 1 else ""
        return (f"the reference's mean return ({reference.mean:.3g}{spread}) is not clearly above random's "
                f"({random_return:.3g})")
    return ""


def summarise(name: str, rows: list[dict], planned: int, random_return: float | None,
              reference_returns: list[float], baseline: bool = False) -> ConfigSummary:
    """Metrics over the seeds' evaluation rows (of one episode set), with relative performance added."""
    rows = [dict(r) for r in rows]
    relative = per_seed_relative([r["mean_return"] for r in rows], random_return, reference_returns)
    for row, value in zip(rows, relative):
        row["relative_performance"] = value
    metrics = {key: mean_std(r.get(key) for r in rows) for key, _ in METRICS}
    return ConfigSummary(name, len(rows), planned, rows, metrics, baseline)


def _rows(cfg: StudyConfig, keys: list[str], episode_set: str) -> list[dict]:
    rows = []
    for key in keys:
        marker = read_marker(cfg.out, key)
        if marker is not None:
            rows.append(marker["result"][episode_set])
    return rows


def reference_of(group: Group, cfg: StudyConfig) -> str:
    """The configuration whose mean return is 100 % in a group ('' when it trained no vector one)."""
    for name in (cfg.reference_config, "vector-ff", "vector-lstm"):
        if name in group.configs:
            return name
    return ""


def group_tables(cfg: StudyConfig, group: Group, episode_set: str, reference_group: Group | None = None) -> dict:
    """{'configs': [ConfigSummary...], 'baselines': [...], 'reference': name, 'reference_group': name,
    'reference_caveat': reference_caveat's text} of a group on one episode set ('random' or 'demo').
    ``reference_group`` supplies the reference runs when the group has none of its own (the ablation is
    measured against the main study)."""
    source = reference_group if reference_group is not None else group
    reference = reference_of(source, cfg)
    reference_rows = _rows(cfg, [eval_key(source.name, reference, s) for s in range(cfg.seeds)], episode_set) \
        if reference else []
    reference_returns = [r["mean_return"] for r in reference_rows]
    baselines = {p: _rows(cfg, [baseline_key(group.num_humans, p, group.task)], episode_set) for p in BASELINE_POLICIES}
    random_rows = baselines["random"]
    random_return = random_rows[0]["mean_return"] if random_rows else None
    configs = [summarise(c, _rows(cfg, [eval_key(group.name, c, s) for s in range(cfg.seeds)], episode_set),
                         cfg.seeds, random_return, reference_returns) for c in group.configs]
    baseline_summaries = [summarise(p, rows, 1, random_return, reference_returns, baseline=True)
                          for p, rows in baselines.items()]
    return {"configs": configs, "baselines": baseline_summaries, "reference": reference,
            "reference_group": source.name,
            "reference_caveat": reference_caveat(mean_std(reference_returns), random_return)}


def study_groups(cfg: StudyConfig) -> dict[str, Group]:
    """The study's groups by name."""
    return {g.name: g for g in groups(cfg)}
