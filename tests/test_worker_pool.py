"""segctl/worker_pool.py with toy work: results in order, an error of the work ends the command, and a
pool stopped by a signal (or by its command's death) leaves no worker running and starts nothing more.
The real commands on it are tested in test_cli_train_ac.py (`--seeds`) and test_sweep.py."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import REPO

from segctl.errors import RunFailed
from segctl.worker_pool import PoolStops, run_on_workers

TESTS = Path(__file__).parent
STOPS = PoolStops(interrupted="the toys in progress end", worker_killed="a toy is lost")


def square(number: int) -> int:
    if number < 0:
        raise RunFailed(f"no square of {number} here")
    return number * number


def wait_for_a_signal(folder: str, index: int) -> None:
    """Toy work that runs until a signal interrupts it (as runner.execute turns one into an interruption);
    it leaves a file for its start and one line per signal it had."""

    def interrupt(signum: int, frame: object) -> None:
        with open(Path(folder) / f"signals-{index}", "a") as signals:
            signals.write(f"{signal.Signals(signum).name}\n")
        raise KeyboardInterrupt

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, interrupt)
    (Path(folder) / f"started-{index}-{os.getpid()}").touch()
    time.sleep(60)


COMMAND = """
import sys
from test_worker_pool import STOPS, wait_for_a_signal
from segctl.errors import RunInterrupted
from segctl.worker_pool import run_on_workers
try:
    run_on_workers(wait_for_a_signal, [(sys.argv[1], index) for index in range(4)], 2, 1, STOPS)
except RunInterrupted as error:
    print(error)
    sys.exit(3)
"""


def test_results_come_back_in_order_and_each_is_reported_once() -> None:
    reported: list[tuple[int, int]] = []
    results = run_on_workers(square, [(n,) for n in range(6)], 2, 1, STOPS, lambda i, r: reported.append((i, r)))
    assert results == [0, 1, 4, 9, 16, 25]
    assert sorted(reported) == list(enumerate(results))


def test_an_error_of_the_work_ends_the_command_with_its_message() -> None:
    with pytest.raises(RunFailed, match="no square of -3 here"):
        run_on_workers(square, [(1,), (-3,), (2,)], 2, 1, STOPS)


@pytest.mark.parametrize(("stop", "received"), [("sigterm", "SIGTERM"), ("ctrl-c", "SIGINT"), ("sigkill", "SIGINT")])
def test_a_stopped_pool_ends_its_work_and_starts_no_more(tmp_path: Path, stop: str, received: str) -> None:
    """Four pieces of work on two workers, stopped while the first two run: SIGTERM to the command, or Ctrl-C
    to its process group, reaches each worker exactly once; after SIGKILL to the command, each worker finds
    itself orphaned and interrupts its work itself. The other two never start, and no worker lives on."""
    from segctl.runs import process_alive

    environment = {**os.environ, "PYTHONPATH": os.pathsep.join([str(TESTS), str(REPO)])}
    command = subprocess.Popen([sys.executable, "-c", COMMAND, str(tmp_path)], env=environment, text=True,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)
    deadline = time.time() + 60
    while len(started := sorted(tmp_path.glob("started-*"))) < 2 and time.time() < deadline:
        time.sleep(0.05)
    workers = [int(path.name.split("-")[2]) for path in started]
    if stop == "ctrl-c":
        os.killpg(command.pid, signal.SIGINT)
    else:
        command.send_signal(signal.SIGTERM if stop == "sigterm" else signal.SIGKILL)
    stdout, stderr = command.communicate(timeout=60)
    deadline = time.time() + 30
    while any(process_alive(pid) for pid in workers) and time.time() < deadline:
        time.sleep(0.05)
    assert not any(process_alive(pid) for pid in workers), "a worker outlived its command"
    assert [path.name.split("-")[1] for path in started] == ["0", "1"], "work started after the signal"
    for index in (0, 1):
        assert (tmp_path / f"signals-{index}").read_text() == f"{received}\n"
    if stop == "sigkill":
        assert command.returncode == -signal.SIGKILL
    else:
        assert command.returncode == 3, stderr
        assert stdout.strip() == f"interrupted by {received}: the toys in progress end"
