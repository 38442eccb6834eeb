"""How segctl compiles its numba kernels: one decorator, and the rules that keep a compiled step cheap.

`kernel` is `numba.njit(cache=True, error_model="numpy")`. The numpy error model lets a float
division by zero give inf or nan (the trial's non-finite checks catch them) instead of a Python
exception: the exception path a division otherwise adds keeps numba from dropping the reference
counts of the function's array arguments.

Those reference counts are atomic operations (about 20 cycles each, and each a memory fence), paid
on every call of a compiled function that numba cannot prove needs none, and on every array view
or record field read in a loop. In the per-step kernels (segctl/rl/kernel/actor_critic.py's run_trial and
what it calls every step) they were a quarter of a trial. Numba's pruning pass removes a call's
pairs only where, between them, nothing else is released; so per-step code follows three rules:

- a record's fields and any view are read once, before the loop, not in it;
- a per-step function takes a 2-D array and a row rather than a row view (`window_factors`);
- an array argument is used on every path through the function (or not at all): one used in only
  one branch is released in the other, and that release keeps every other pair.

`benchmarks/kernel_fingerprints.py` checks that a kernel change of this kind leaves every preset's
numbers as they were; `benchmarks/kernel_speed.py` measures it.
"""

from __future__ import annotations

from numba import njit

kernel = njit(cache=True, error_model="numpy")
"""The decorator of every compiled function in segctl."""

inlined_kernel = njit(cache=True, error_model="numpy", inline="always")
"""`kernel`, inlined by numba into each caller: for the small per-dimension helpers of a per-step
function, whose calls would otherwise keep that function's reference counts."""
