"""segctl: learning to balance a two-wheeled segway with actor-critic reinforcement learning.

Importing segctl registers the Gymnasium environments `segctl/Segway-v1` and `-v0`: at once if
gymnasium is already imported, otherwise the moment it is (a post-import hook), so the
command line does not pay for importing gymnasium when it does not use it.
"""

from __future__ import annotations

import importlib.abc
import importlib.util
import sys
from types import ModuleType
from typing import Any

from segctl import cpu_profile, kernel_cache
from segctl.threads import fix_library_threads

__version__ = "0.1.0"

# before torch, numpy or numba load in any segctl process: the CPU profile, the thread settings, and
# where numba keeps the kernels (a folder per version of their sources and profile: segctl/kernel_cache.py)
CPU_PROFILE = cpu_profile.apply()
fix_library_threads()
KERNEL_CACHE = kernel_cache.apply(CPU_PROFILE)

ENV_ID = "segctl/Segway-v1"
"""The observation is the observed variables; `segctl/Segway-v0` gives the full state (segway/env.py)."""
ENV_VERSIONS = {"segctl/Segway-v1": "observed", "segctl/Segway-v0": "state"}


def _register_env(gymnasium: ModuleType) -> None:
    for env_id, observation in ENV_VERSIONS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point="segctl.segway.env:SegwayEnv",
                               kwargs={"observation": observation})


class _RegisterWhenGymnasiumLoads(importlib.abc.MetaPathFinder):
    """Finds gymnasium's real spec once and registers the env right after gymnasium executes."""

    def find_spec(self, fullname: str, path: Any = None, target: Any = None) -> Any:
        if fullname != "gymnasium":
            return None
        sys.meta_path.remove(self)
        spec = importlib.util.find_spec(fullname)
        if spec is not None and spec.loader is not None:
            execute = spec.loader.exec_module

            def execute_and_register(module: ModuleType) -> None:
                execute(module)
                _register_env(module)

            spec.loader.exec_module = execute_and_register  # type: ignore[method-assign]
        return spec


if "gymnasium" in sys.modules:
    _register_env(sys.modules["gymnasium"])
elif not any(isinstance(finder, _RegisterWhenGymnasiumLoads) for finder in sys.meta_path):
    sys.meta_path.insert(0, _RegisterWhenGymnasiumLoads())
