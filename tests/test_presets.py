"""Every shipped preset is a valid config of its command (a sweep: its base and whole space too)."""

from __future__ import annotations

from pathlib import Path

import pytest
from conftest import CONFIGS, REPO

from segctl.commands.sweep import checked_base
from segctl.config import (
    CollectConfig,
    SaeConfig,
    SweepConfig,
    TrainAcConfig,
    load_config,
    read_toml,
    validate_config,
)
from segctl.errors import InputError
from segctl.runner import Context

MODELS = {"collect": CollectConfig, "sae": SaeConfig, "ac": TrainAcConfig, "er": TrainAcConfig, "mlac": TrainAcConfig,
          "mbac": TrainAcConfig,
          "drl": TrainAcConfig, "sweep": SweepConfig, "plant": TrainAcConfig}  # a plant file: a train-ac [plant]


@pytest.mark.parametrize("preset", sorted(CONFIGS.glob("*.toml")), ids=lambda p: p.name)
def test_preset_is_valid(preset: Path, monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    model = MODELS[preset.stem.split("-")[0]]
    config = validate_config(model, read_toml(preset))
    if isinstance(config, SweepConfig):
        monkeypatch.chdir(REPO)  # bases are named relative to the repository, as the README runs them
        context = Context(tmp_path, 1e9)
        if config.encoder is None:
            checked_base(config, context)  # the space against the base, and the base as train-ac prepares it
        else:  # sweep-drl's encoder is a run: only the space against the base
            with pytest.raises(InputError, match="no completed train-sae run"):
                checked_base(config, context)




def test_a_preset_loads_the_same_from_a_path_or_its_name() -> None:
    """`load_config` takes the preset as a Path or as a str (the way a script or a notebook names it)."""
    path = CONFIGS / "mbac-full-realistic-filtered.toml"
    assert load_config(TrainAcConfig, str(path)) == load_config(TrainAcConfig, path)
