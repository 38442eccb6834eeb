"""`segctl collect`: feedback-controller data to data.h5 (thesis Section 4.1.2)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from segctl.config import CollectConfig, load_config
from segctl.memory import collect_needs
from segctl.runner import Context, Plan
from segctl.runs import Run


def prepare(context: Context, config_path: Path | None = None, overrides: list[str] | None = None,
            seed: int | None = None) -> Plan:
    config = load_config(CollectConfig, config_path, overrides, seed)
    samples = config.episodes * int(round(config.duration / config.sample_time))
    return Plan("collect", config, run_collect, needs=collect_needs(samples))


def run_collect(config: CollectConfig, run: Run) -> dict[str, Any]:
    from segctl.collection import collect, collection_summary
    from segctl.data import write_data
    from segctl.progress import progress_bar

    with progress_bar("collect", config.episodes) as advance:
        data = collect(config, on_episode=lambda episode: advance(f"episode {episode + 1}"))
    write_data(run.artifact("data.h5"), data, config.model_dump(mode="json"))
    summary = collection_summary(data)
    run.log_metrics({"episodes": config.episodes, **{k: v for k, v in summary.items() if not isinstance(v, dict)}})
    return summary
