"""`segctl collect`: feedback-controller data to data.h5 (thesis Section 4.1.2)."""

from __future__ import annotations

from typing import Any

from segctl.config import CollectConfig
from segctl.data import write_data
from segctl.progress import progress_bar
from segctl.runs import Run
from segctl.segway.collection import collect, collection_summary


def run_collect(config: CollectConfig, run: Run) -> dict[str, Any]:
    with progress_bar("collect", config.episodes) as advance:
        data = collect(config, on_episode=lambda episode: advance(f"episode {episode + 1}"))
    write_data(run.artifact("data.h5"), data, config.model_dump(mode="json"))
    summary = collection_summary(data)
    run.log_metrics({"episodes": config.episodes, **{k: v for k, v in summary.items() if not isinstance(v, dict)}})
    return summary
