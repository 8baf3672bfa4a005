"""Design studies: a population crossed with a task grid, predicted, summarised, at scale.

- :mod:`.spec`: the study specification (TOML), checked before any work;
- :mod:`.population`: stature percentiles by sex and age group, or given people;
- :mod:`.summaries`: per-phase summaries (peak trunk flexion, L5/S1
  compression, lifting index, hand heights), vectorised;
- :mod:`.engine`: the grid, its partitions (in this process or on
  ``dask.distributed``), written as Parquet (trajectories as Zarr), resumed;
- :mod:`.figures`: heatmaps over two factors, the share over a threshold.

See ``docs/study.md``.
"""

from __future__ import annotations

from .engine import Plan, StudyResult, load_results, plan_study, run_study
from .figures import heatmap, share_over
from .population import percentile_population, stature_table
from .spec import StudySpec, load_spec, parse_spec

__all__ = [
    "Plan",
    "StudyResult",
    "StudySpec",
    "heatmap",
    "load_results",
    "load_spec",
    "parse_spec",
    "percentile_population",
    "plan_study",
    "run_study",
    "share_over",
    "stature_table",
]
