"""Faults on the link (#6): outages, lossy uploads, a link killed mid-upload, a full disk.

Every vehicle, relay and tool is a real process on loopback; the relay impairs the traffic
with a seeded generator, and an outage is the relay process stopped (SIGSTOP) or killed.
"""

from __future__ import annotations

import json
import os
import resource
import signal
import subprocess
import time
from pathlib import Path

import pytest
from sitl_procs import bridge, fly, free_udp_port, running_relay, running_sim

from sitl_bridge.params.files import read_params


def _download(port: int, path: Path) -> dict[str, float]:
    out = subprocess.run(bridge("params", "download", "--connect", f"udpout:127.0.0.1:{port}",
                                "-o", str(path)), capture_output=True, text=True, timeout=60,
                         check=False)
    assert out.returncode == 0, out.stderr
    return read_params(path).values


def _export(design_json: Path, tmp_path: Path) -> Path:
    path = tmp_path / "design.params"
    out = subprocess.run(bridge("params", "export", str(design_json), "-o", str(path)),
                         capture_output=True, text=True, timeout=60, check=False)
    assert out.returncode == 0, out.stderr
    return path


@pytest.mark.alone  # a real-time outage of 2 s, measured in the log to +-0.3 s
def test_outage_past_the_watchdog_fails_safe_and_recovers(design_json: Path,
                                                          tmp_path: Path) -> None:
    vport, rport = free_udp_port(), free_udp_port()
    stats, log = tmp_path / "stats.json", tmp_path / "outage.mcap"
    with running_sim(vport, "--stats", str(stats)), \
            running_relay(vport, rport, "--blackout", "3.5:2.0"):
        out = fly(rport, design_json, "--duration", "10", "--init", "0.3,-0.2,0.1",
                  "--telemetry-timeout", "5", "--record", str(log))
    assert out.returncode == 0, out.stderr
    st = json.loads(stats.read_text())
    assert st["failsafes"] == 1  # the vehicle held level on its own during the outage
    info = subprocess.run(bridge("log", "info", str(log)), capture_output=True, text=True,
                          timeout=60, check=False)
    assert "offboard setpoints back" in info.stdout  # and came back when the link did
    gap = int(info.stdout.split("no ATTITUDE for ")[1].split(" ms")[0])
    assert 1800 <= gap <= 2300  # the log names the outage
    err = float(out.stdout.split("final attitude error ")[1].split()[0])
    assert err < 0.02


def test_lossy_flight_log_says_how_many_setpoints_were_lost(design_json: Path,
                                                            tmp_path: Path) -> None:
    vport, rport = free_udp_port(), free_udp_port()
    log, stats = tmp_path / "lossy.mcap", tmp_path / "stats.json"
    with running_sim(vport, "--stats", str(stats)), \
            running_relay(vport, rport, "--loss", "0.2", "--delay-ms", "20", "--jitter-ms", "10",
                          "--seed", "9"):
        out = fly(rport, design_json, "--duration", "6", "--record", str(log))
    assert out.returncode == 0, out.stderr
    info = subprocess.run(bridge("log", "info", str(log)), capture_output=True, text=True,
                          timeout=60, check=False)
    line = next(s for s in info.stdout.splitlines() if "link: setpoints:" in s)
    sent = int(line.split("setpoints: ")[1].split(" sent")[0])
    applied = int(line.split("sent, ")[1].split(" applied")[0])
    lost = int(line.split("vehicle, ")[1].split(" lost")[0])
    assert sent - applied == lost
    assert 0.12 * sent < lost < 0.28 * sent  # 20 % loss on the way up (jitter keeps order)
    # what the log says was applied is what the vehicle counted (its own stats file, which
    # no loss can drop)
    assert json.loads(stats.read_text())["setpoints"] == applied
    # the vehicle's own STATUSTEXT says the same, when the 20 % loss lets it through
    vline = [s for s in info.stdout.splitlines() if "vehicle: disarmed:" in s]
    if vline:
        assert int(vline[0].split("disarmed: ")[1].split(" setpoints")[0]) == applied
        assert vline[0].endswith("applied, 0 stale")


def test_upload_through_30_percent_loss_completes_and_verifies(design_json: Path,
                                                               tmp_path: Path) -> None:
    vport, rport = free_udp_port(), free_udp_port()
    params = _export(design_json, tmp_path)
    want = read_params(params).values
    with running_sim(vport), running_relay(vport, rport, "--loss", "0.3", "--delay-ms", "20",
                                   "--jitter-ms", "10", "--seed", "4"):
        before = _download(vport, tmp_path / "before.params")
        assert any(before[n] != v for n, v in want.items())  # the upload changes something
        up = subprocess.run(bridge("params", "upload", str(params), "--design", str(design_json),
                                   "--connect", f"udpout:127.0.0.1:{rport}"),
                            capture_output=True, text=True, timeout=120, check=False)
        after = _download(vport, tmp_path / "after.params")  # directly, not through the relay
    assert up.returncode == 0, up.stdout + up.stderr
    assert f"{len(want)} parameters set and verified" in up.stdout
    for name, value in want.items():
        assert after[name] == value, name  # float32 values as written in the file


def _upload_until_first_set(params: Path, design_json: Path, rport: int
                            ) -> subprocess.Popen[str]:
    up = subprocess.Popen(bridge("params", "upload", str(params), "--design", str(design_json),
                                 "--connect", f"udpout:127.0.0.1:{rport}", "--timeout", "0.2",
                                 "--retries", "10"),
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert up.stderr is not None
    for line in up.stderr:
        if " set to " in line:
            return up
    raise AssertionError(f"upload ended before setting anything: {up.communicate()}")


def test_link_killed_mid_upload_and_back_leaves_the_old_values(design_json: Path,
                                                               tmp_path: Path) -> None:
    vport, rport = free_udp_port(), free_udp_port()
    params = _export(design_json, tmp_path)
    with running_sim(vport):
        before = _download(vport, tmp_path / "before.params")
        with running_relay(vport, rport, "--delay-ms", "40") as rl:
            up = _upload_until_first_set(params, design_json, rport)
            os.kill(rl.proc.pid, signal.SIGSTOP)  # the link dies mid-upload...
            time.sleep(3.0)  # ...longer than 0.2 s x 10 tries...
            os.kill(rl.proc.pid, signal.SIGCONT)  # ...and comes back
            out, err = up.communicate(timeout=60)
        after = _download(vport, tmp_path / "after.params")
    assert up.returncode == 4, out + err  # a link failure, not a refusal
    assert "old values were restored and verified" in out
    assert "restored" in out
    assert after == before  # every parameter on its old value


def test_link_that_never_returns_says_which_parameters_hold_what(design_json: Path,
                                                                 tmp_path: Path) -> None:
    vport, rport = free_udp_port(), free_udp_port()
    params = _export(design_json, tmp_path)
    new = read_params(params).values
    with running_sim(vport):
        before = _download(vport, tmp_path / "before.params")
        with running_relay(vport, rport, "--delay-ms", "40") as rl:
            up = _upload_until_first_set(params, design_json, rport)
            rl.proc.kill()  # gone for good
            out, err = up.communicate(timeout=120)
        now = _download(vport, tmp_path / "now.params")
        assert up.returncode == 4, out + err
        held = out.split("On the vehicle now: ")[1].split(". When the link")[0]
        items = held.split("; ")  # the odd ones by name, then "the other N: old"
        rest = [i for i in items if i.startswith("the other ")]
        states = dict(i.split(": ", 1) for i in items if not i.startswith("the other "))
        n_rest = int(rest[0].split()[2].rstrip(":")) if rest else 0
        assert len(states) + n_rest == len(new)
        states.update({n: "old" for n in new if n not in states})
        for name, state in states.items():  # what the tool says is what the vehicle holds
            if state == "old":
                assert now[name] == before[name], name
            elif state.startswith("NEW"):
                assert now[name] == new[name], name
            else:
                assert state == "old or new (unknown)"
                assert now[name] in (before[name], new[name])
        assert any(s.startswith("NEW") or "unknown" in s for s in states.values())
        restore = out.split("restore every one of them with: ")[1].split()
        assert restore[:3] == ["sitl-bridge", "params", "upload"]
        rb = subprocess.run(bridge(*restore[1:4], "--connect", f"udpout:127.0.0.1:{vport}",
                                   "--force"), capture_output=True, text=True, timeout=60,
                            check=False)
        assert rb.returncode == 0, rb.stdout + rb.stderr
        restored = _download(vport, tmp_path / "restored.params")
    assert restored == before


@pytest.mark.alone  # exactly one failsafe: a streamer starved on a loaded machine adds one
def test_full_disk_ends_the_flight_safely_with_a_readable_file(design_json: Path,
                                                               tmp_path: Path) -> None:
    port = free_udp_port()
    stats, log = tmp_path / "stats.json", tmp_path / "full.mcap"
    limit = 400_000  # bytes: a file size limit makes writes fail as a full disk does

    def small_disk() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    with running_sim(port, "--stats", str(stats)):
        out = subprocess.run(bridge("fly", "--design", str(design_json), "--connect",
                                    f"udpout:127.0.0.1:{port}", "--duration", "20", "--record",
                                    str(log)), capture_output=True, text=True, timeout=60,
                             check=False, preexec_fn=small_disk)
        time.sleep(0.6)  # the vehicle, no longer fed, goes to its level hold
    assert out.returncode == 6, out.stderr
    errors = [s for s in out.stderr.splitlines() if "error:" in s]
    assert len(errors) == 1
    assert "File too large" in errors[0]
    assert str(log) in errors[0]
    assert "Traceback" not in out.stderr
    assert json.loads(stats.read_text())["failsafes"] == 1
    info = subprocess.run(bridge("log", "info", str(log)), capture_output=True, text=True,
                          timeout=60, check=False)
    assert info.returncode == 0, info.stderr
    assert "NOT closed cleanly" in info.stdout
    assert log.stat().st_size <= limit
