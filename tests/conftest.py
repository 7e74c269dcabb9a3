import os

os.environ.setdefault("MPLBACKEND", "Agg")

import matplotlib  # noqa: E402

matplotlib.use("Agg")


# ------------------------------------------------------------------ compiled loops, once each
# On a cold Numba cache every kernel set's loop compiles once per process that first runs it
# (35-60 s each on the 2-core machine; a batch reuses the single run's compiled loop). Under
# pytest-xdist each worker would compile every set itself; here the workers compile them in
# turn from different ends of one list before any test, each under the loop module's lock file
# (adaptarm.jit.binding.first_call), so every function compiles once and the
# other worker loads it from the disk cache.
import copy  # noqa: E402
from pathlib import Path  # noqa: E402

import pytest  # noqa: E402

_EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _short(raw, **sim):
    raw = copy.deepcopy(raw)
    s = raw.setdefault("simulation", {})
    for key in ("method", "rtol", "atol", "max_evaluations"):
        s.pop(key, None)
    s.update(mode="sampled", duration=0.004, rate_hz=1000.0, output_dt=0.001, substeps=1, **sim)
    return raw


def _warm_simulate(name, drop=(), **edit):
    def run():
        import adaptarm
        from adaptarm.scenario import read_toml

        raw = read_toml(_EXAMPLES / name) if name else {}
        for section, values in edit.items():
            raw[section] = dict(raw.get(section, {}), **values)
        for key in drop:
            section, _, name_ = key.partition(".")
            raw[section].pop(name_, None)
        adaptarm.simulate(_short(raw, engine="compiled"))

    return run


def _warm_batch(parallel):
    def run():
        from adaptarm.batch import run_batch
        from adaptarm.scenario import read_toml

        raw = _short(read_toml(_EXAMPLES / "paper.toml"))
        run_batch([raw, raw], parallel=parallel)

    return run


def _warm_realtime():
    from adaptarm.models import get_model
    from adaptarm.realtime import Controller
    from adaptarm.trajectories import Cubic

    ctrl = Controller(
        get_model("two-link-paper"),
        Cubic([0.0, 0.0], [1.0, 2.0], 1.0),
        A_hat=1.0,
        K=20.0,
        Ki=40.0,
        Gamma=0.5,
    )
    ctrl.step(0.0, [0.0, 0.0], [0.0, 0.0])


def _warm_batch_urdf():
    from adaptarm.batch import run_batch
    from adaptarm.scenario import read_toml

    raw = _short(read_toml(_EXAMPLES / "panda.toml"))
    run_batch([raw, raw], parallel=True)


_PLANAR = dict(
    robot={"model": "planar-3link"},
    plant={"input_scaling": [1.0] * 3},
    controller={"K": 5.0, "gamma": 1.0},
    trajectory={"q0": [0.0] * 3, "qf": [0.5] * 3, "tf": 1.0},
)

# two halves of about equal compile time (worker gw0 starts at the first, gw1 at the second);
# each item the first run of a loop (a kernel set and a law set) or of a batch
_WARM = [
    _warm_simulate("paper.toml"),
    _warm_batch(False),
    _warm_simulate(
        "paper.toml",
        drop=("controller.initial_parameters",),
        controller={"friction": True},
        plant={"viscous": [0.1, 0.1]},
    ),
    _warm_simulate("ur5.toml", plant={"engine": "pinocchio"}),
    _warm_simulate(
        None,
        **dict(
            _PLANAR,
            controller={"K": 5.0, "gamma": 1.0, "friction": True},
            plant={"input_scaling": [1.0] * 3, "viscous": [0.1] * 3},
        ),
    ),
    _warm_realtime,
    # the loop of the laws that probe (composite adaptation, concurrent learning), on the
    # models the tests run them on
    _warm_simulate("laws.toml"),
    _warm_simulate("ur5.toml", plant={"engine": "pinocchio"}, controller={"friction": False}),
    _warm_batch(True),
    _warm_simulate(None, **_PLANAR),
    _warm_batch_urdf,
    _warm_simulate(None, **dict(_PLANAR, controller={"law": "composite", "K": 5.0, "gamma": 1.0})),
]


@pytest.fixture(scope="session", autouse=True)
def _compiled_loops_once():
    """Each worker runs the warm-up list from its own starting point (a warm cache: each item
    only loads). A failing item is left to the tests that need it to report."""
    worker = os.environ.get("PYTEST_XDIST_WORKER", "")
    count = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1") or 1)
    if not worker.startswith("gw") or count < 2:
        yield
        return
    k = int(worker[2:]) % count
    start = k * len(_WARM) // count
    for item in _WARM[start:] + _WARM[:start]:
        try:
            item()
        except Exception:  # noqa: BLE001 - a test of that feature reports it properly
            pass
    yield


@pytest.fixture
def silent_server():
    """A TCP server on 127.0.0.1 that accepts connections and never answers: its address."""
    import socket
    import threading

    srv = socket.create_server(("127.0.0.1", 0))
    conns = []

    def accept():
        while True:
            try:
                conns.append(srv.accept()[0])
            except OSError:
                return

    threading.Thread(target=accept, daemon=True).start()
    yield f"tcp://127.0.0.1:{srv.getsockname()[1]}"
    srv.close()
    for c in conns:
        c.close()


@pytest.fixture
def dask_waits_end(tmp_path, silent_server):
    """``check(command, study_file)``: ``adaptarm COMMAND FILE --backend dask`` against a
    scheduler that accepts and never answers, then against one without workers, each in a
    process of its own (a wait without end fails the test, not the suite): one line, exit 2,
    within about ``--connect-timeout``, and no output folder left."""
    import subprocess
    import sys
    import time

    distributed = pytest.importorskip("distributed")

    def run(command, study, address):
        t0 = time.monotonic()
        p = subprocess.run(
            [
                sys.executable,
                "-m",
                "adaptarm",
                command,
                str(study),
                "--out",
                str(tmp_path / "deep" / "o"),
                "--backend",
                "dask",
                "--scheduler",
                address,
                "--connect-timeout",
                "2",
                "--no-progress",
            ],
            capture_output=True,
            text=True,
            timeout=120,
        )
        return p.returncode, time.monotonic() - t0, p.stderr

    def check(command, study):
        rc, took, err = run(command, study, silent_server)
        assert rc == 2 and err.count("\n") == 1 and took < 30, (took, err)
        assert err.startswith("adaptarm: error: --scheduler") and "cannot connect" in err
        assert not (tmp_path / "deep").exists()
        with distributed.LocalCluster(
            n_workers=0, processes=False, protocol="tcp", host="127.0.0.1", dashboard_address=None
        ) as cluster:
            rc, took, err = run(command, study, cluster.scheduler_address)
        assert rc == 2 and err.count("\n") == 1 and took < 30, (took, err)
        assert "no worker" in err and "--connect-timeout" in err
        assert not (tmp_path / "deep").exists()

    return check
