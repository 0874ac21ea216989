"""The sweep's promises of trust round 3 (issue 24): it never writes into a folder that is
not its own, its grid points never collide, its cluster listens on loopback only, and a
--scheduler address is one it can use safely or a one-line refusal."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from testbed.cli import main


def test_a_sweep_refuses_a_run_folder_and_leaves_it_untouched(tmp_path, capsys):
    """Issue 24 #1: `h4 run ... --out R; h4 sweep ... --out R` replaced R's summary.md and
    recording.rrd. Now: exit 2, one line naming R, every file of the run byte-identical and
    no sweep file added. Catches a sweep that writes over (or beside) another command's files."""
    import tests.sweep_experiments  # noqa: F401  (registers the probe experiment)

    out = tmp_path / "R"
    assert main(["run", "sweep-probe", "--seed", "0", "--out", str(out)]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    capsys.readouterr()
    code = main(["sweep", "table3", "--seeds", "0", "--workers", "1", "--out", str(out)])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(out) in err[0] and "not a sweep folder" in err[0], err
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def test_a_sweep_folder_of_its_own_is_accepted(tmp_path):
    """The folders a sweep may use: new, empty, holding only runs/ (interrupted before its
    sweep.json) or holding a sweep.json. Catches a check so strict a sweep cannot resume."""
    from testbed.sweep_spec import check_own_folder

    check_own_folder(tmp_path / "new")
    (tmp_path / "empty").mkdir()
    check_own_folder(tmp_path / "empty")
    (tmp_path / "interrupted" / "runs").mkdir(parents=True)
    check_own_folder(tmp_path / "interrupted")
    done = tmp_path / "done"
    (done / "runs").mkdir(parents=True)
    (done / "sweep.json").write_text(json.dumps({"tasks": []}))
    (done / "summary.md").write_text("")
    check_own_folder(done)
    assert Path(done / "sweep.json").exists()


def test_grid_points_that_read_alike_keep_their_own_folders(tmp_path):
    """Issue 24 #3: `--grid robot=/a/h4.toml,/a_h4.toml` sanitised both points to one folder
    name and Dask key: one task ran and sweep.json gave both its results. Now two folders,
    each run with its own value (the probe echoes it), and the same command resumes with
    both complete. Catches a slug that drops what it replaced. (In this process,
    `h4_here`: the folders and keys are the sweep's, not the process's.)"""
    from tests.test_sweep import h4_here

    out = tmp_path / "sweep"
    # --no-dashboard: as in test_sweep's interrupted sweep (the loopback test below keeps it)
    args = ["sweep", "sweep-probe", "--seeds", "0", "--grid", "label=/a/h4.toml,/a_h4.toml",
            "--workers", "1", "--no-dashboard", "--out", str(out)]  # fmt: skip
    res = h4_here(*args)
    assert res.returncode == 0, res.stderr
    tasks = json.loads((out / "sweep.json").read_text())["tasks"]
    assert [t["grid"]["label"] for t in tasks] == ["/a/h4.toml", "/a_h4.toml"]
    assert tasks[0]["run"] != tasks[1]["run"]
    for t in tasks:
        assert t["results"]["label"] == t["grid"]["label"]
        config = json.loads((out / t["run"] / "config.json").read_text())
        assert config["options"]["label"] == t["grid"]["label"]
    res = h4_here(*args)
    assert res.returncode == 0 and "all 2 tasks already complete" in res.stderr, res.stderr


def test_slugs_by_hand():
    """Plain values stay readable; a replaced character adds a hash, so points differing only
    there differ; a value twice on the grid is refused. Catches the collision coming back."""
    import pytest

    from calib.errors import CalibError
    from testbed.sweep_spec import parse_grid, point_slug

    assert point_slug({"robot": "smart_h4", "n": 50}) == "robot=smart_h4,n=50"
    a, b = point_slug({"robot": "/a/h4.toml"}), point_slug({"robot": "/a_h4.toml"})
    assert a != b and a.startswith("robot=_a_h4.toml-") and "/" not in a + b
    assert point_slug({"m": "2"}) != point_slug({"m": 2})
    with pytest.raises(CalibError, match="twice"):
        parse_grid(["scale=1,1.0"])


def _listening(pid: int) -> set[tuple[str, int]]:
    """The (address, port) pairs the process `pid` and its children listen on (TCP)."""
    import psutil

    root = psutil.Process(pid)
    out = set()
    for proc in [root, *root.children(recursive=True)]:
        try:
            conns = proc.net_connections(kind="inet")
        except (psutil.NoSuchProcess, psutil.AccessDenied):
            continue
        out |= {(c.laddr.ip, c.laddr.port) for c in conns if c.status == psutil.CONN_LISTEN}
    return out


def test_a_local_sweep_listens_on_loopback_only(tmp_path):
    """Issue 24 #8: the local cluster's dashboard listened on 0.0.0.0:8787, reachable from
    other machines. While a sweep runs, every listening socket of it and its workers is on
    127.0.0.1 or ::1 (the scheduler, the dashboard, the workers and nannies: at least three
    are seen, so the test looks at a running cluster). Catches any part bound to all
    interfaces."""
    import os
    import subprocess
    import sys
    import time

    from tests.test_sweep import PROBE, REPO

    out = tmp_path / "sweep"
    # one task of 4 s: the cluster is up (and polled every 0.2 s) from its start to its close
    args = ["sweep", "sweep-probe", "--seeds", "0", "--option", "sleep_s=4",
            "--workers", "1", "--dashboard", "--out", str(out)]  # fmt: skip
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.Popen([sys.executable, "-c", PROBE, *args], cwd=REPO, env=env,
                            stderr=subprocess.PIPE, text=True)  # fmt: skip
    seen: set[tuple[str, int]] = set()
    try:
        deadline = time.monotonic() + 120
        while proc.poll() is None and time.monotonic() < deadline:
            seen |= _listening(proc.pid)
            time.sleep(0.2)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert len(seen) >= 3, seen
    assert {ip for ip, _ in seen} <= {"127.0.0.1", "::1"}, seen
    assert "dashboard: http://127.0.0.1:" in err


def test_a_killed_workers_temporary_folder_is_removed_and_said(tmp_path, capsys):
    """Issue 24 #13: a SIGKILLed worker's `.seed-1.*` temporary folder stayed (Dask ran the
    task again elsewhere, so it was complete and its folder never looked at again). The next
    run removes it and says so, even with every task complete. Catches the clean-up limited
    to the tasks still to run."""
    import tests.sweep_experiments  # noqa: F401  (registers the probe experiment)

    out = tmp_path / "sweep"
    for seed in (0, 1):  # both tasks complete, as the sweep would have left them
        run = out / "runs" / "default" / f"seed-{seed}"
        assert main(["run", "sweep-probe", "--seed", str(seed), "--out", str(run)]) == 0
    stale = out / "runs" / "default" / ".seed-1.k1ll3d"
    stale.mkdir()
    (stale / "recording.rrd").write_bytes(b"half")
    capsys.readouterr()
    assert main(["sweep", "sweep-probe", "--seeds", "0-1", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "removed 1 temporary run folder left by a killed run" in err, err
    assert "all 2 tasks already complete" in err
    assert not stale.exists()
    assert sorted(p.name for p in (out / "runs" / "default").iterdir()) == ["seed-0", "seed-1"]


BAD_SCHEDULERS = ["http://h:80", "inproc://x", "ucx://10.0.0.1:13337", "garbage", "tcp://[::1",
                  "tcp://h", "tls://127.0.0.1:8786"]  # fmt: skip


@pytest.mark.parametrize("address", BAD_SCHEDULERS)
def test_a_bad_scheduler_address_is_one_line_and_starts_nothing(tmp_path, capsys, address):
    """Issue 24 #9/#12: these gave tracebacks (or an attempt to connect). Each: exit 2, one
    line naming the address, before any connection or folder; tls:// without Dask's TLS
    configuration names the keys to set."""
    out = tmp_path / "sweep"
    code = main(["sweep", "sweep-probe", "--seeds", "0", "--scheduler", address, "--out", str(out)])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and address in err[0] and "Traceback" not in err[0], err
    if address.startswith("tls://"):
        assert "distributed.comm.tls.ca-file" in err[0]
    assert not out.exists()


def _certificate(folder: Path) -> tuple[Path, Path]:
    """A self-signed certificate for 127.0.0.1 (its own CA) and its key, made by openssl."""
    import shutil
    import subprocess

    if shutil.which("openssl") is None:
        pytest.skip("openssl is not installed")
    cert, key = folder / "cert.pem", folder / "key.pem"
    subprocess.run(
        ["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", str(key),
         "-out", str(cert), "-days", "1", "-subj", "/CN=127.0.0.1",
         "-addext", "subjectAltName=IP:127.0.0.1"],
        check=True, capture_output=True, timeout=60,
    )  # fmt: skip
    return cert, key


@pytest.mark.slow
def test_a_sweep_on_a_tls_scheduler(tmp_path):
    """Issue 24 #9: `tls://` gave a traceback. A scheduler and worker that speak TLS only
    (certificates required both ways); `h4 sweep --scheduler tls://...` with Dask's TLS
    configuration in the environment runs the tasks there, and without it is refused.
    Catches the security configuration not passed to the Client."""
    import os

    from distributed import LocalCluster, Security

    import tests.sweep_experiments  # noqa: F401  (the worker runs the probe in this process)
    from tests.test_sweep import h4, h4_here

    cert, key = _certificate(tmp_path)
    security = Security(tls_ca_file=str(cert), tls_scheduler_cert=str(cert),
                        tls_scheduler_key=str(key), tls_worker_cert=str(cert),
                        tls_worker_key=str(key), tls_client_cert=str(cert),
                        tls_client_key=str(key), require_encryption=True)  # fmt: skip
    cluster = LocalCluster(n_workers=1, threads_per_worker=1, processes=False, protocol="tls://",
                           host="127.0.0.1", security=security, dashboard_address=None)  # fmt: skip
    with cluster:
        address = cluster.scheduler_address
        assert address.startswith("tls://")
        out = tmp_path / "sweep"
        env = {
            "DASK_DISTRIBUTED__COMM__TLS__CA_FILE": str(cert),
            "DASK_DISTRIBUTED__COMM__TLS__CLIENT__CERT": str(cert),
            "DASK_DISTRIBUTED__COMM__TLS__CLIENT__KEY": str(key),
        }
        old = {k: os.environ.get(k) for k in env}
        os.environ.update(env)
        try:
            res = h4("sweep", "sweep-probe", "--seeds", "0-1", "--scheduler", address,
                     "--timeout", "30", "--out", str(out))  # fmt: skip
        finally:
            for k, v in old.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
        assert res.returncode == 0, res.stderr
        tasks = json.loads((out / "sweep.json").read_text())["tasks"]
        assert [t["results"]["score"]["a"] for t in tasks] == [0.0, 1.0]
        # without the configuration (this process has none: the variables above were set for
        # the subprocess only, after Dask read its configuration): refused, in this process
        res = h4_here("sweep", "sweep-probe", "--seeds", "0-1", "--scheduler", address,
                      "--out", str(tmp_path / "other"))  # fmt: skip
        assert res.returncode == 2 and "needs Dask's TLS configuration" in res.stderr
