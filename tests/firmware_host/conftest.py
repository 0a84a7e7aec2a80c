"""Closed-loop runs shared by the test modules of this folder.

A run on the virtual clock is deterministic (same config + seed => byte-identical tick log),
so two modules that assert different things about the same run need not each make it: the
session-scoped `sim_runs` makes each (config, overrides, path, seed) once and hands the same
(summary, run folder, result) to every test that asks. The run folder's plots are drawn the
first time a test asks for them.

Under pytest-xdist each worker has its own session: the tests that share a run are kept on
one worker (the `sim_reference` and `sim_stressed` xdist groups, tests/conftest.py), and
the two groups run on two workers at once.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from firmware_host import plots, session

CONFIG = "configs/sim.toml"


class SimRuns:
    """session.execute(), once per (config, overrides, path, seed)."""

    def __init__(self, out: Path) -> None:
        self.out = out
        self._runs: dict[tuple, tuple[dict, Path, object]] = {}
        self._plotted: set[tuple] = set()
        self.executed = 0  # runs made (the rest were shared)

    def get(
        self, path: str, sets: tuple[str, ...] = (), *, config: str = CONFIG, with_plots=True
    ) -> tuple[dict, Path, object]:
        cfg = session.resolve_config(config, list(sets))
        key = (config, tuple(sets), path, cfg.sim.seed)
        if key not in self._runs:
            # plots are drawn below, when a test wants them: not for every run
            with pytest.MonkeyPatch.context() as mp:
                mp.setattr(session.plots, "write_all", lambda *a, **k: None)
                self._runs[key] = session.execute(cfg, path, self.out / f"run{len(self._runs)}")
            self.executed += 1
        s, run_dir, result = self._runs[key]
        if with_plots and key not in self._plotted:
            plots.write_all(result, session.get_path(path, cfg), run_dir, 1e9 / result.period_ns)
            self._plotted.add(key)
        return s, run_dir, result


@pytest.fixture(scope="session")
def sim_runs(tmp_path_factory) -> SimRuns:
    return SimRuns(tmp_path_factory.mktemp("sim_runs"))
