"""The client against a misbehaving fake server: one-line errors or skipped-and-counted, never a hang."""
from __future__ import annotations

import socket

import pytest

from sim.simspark.client import ConnectFailed, ProtocolError, ServerClosed, ServerTimeout, SimSparkClient
from sim.simspark.device import SimSparkDevice
from tests.simspark.bounded import run_bounded

TIMEOUT = 1.0   # the client's per-message deadline in these tests


def _device(fs, **kw) -> SimSparkDevice:  # noqa: ANN001
    return SimSparkDevice(port=fs.port, timeout=TIMEOUT, mode=kw.pop("mode", "sync"), settle_cycles=5, **kw)


def _run(dev: SimSparkDevice, cycles: int) -> list:
    frames = [dev.start()]
    for _ in range(cycles):
        frames.append(dev.step())
    return frames


def _one_line(e: BaseException) -> str:
    msg = str(e)
    assert msg and "\n" not in msg, f"not one line: {msg!r}"
    return msg


def test_clean_run_has_no_errors(fake_server) -> None:  # noqa: ANN001
    fs = fake_server(mode="sync")
    dev = _device(fs)
    frames, err = run_bounded(lambda: _run(dev, 20))
    dev.close()
    assert err is None
    assert [round(f.time - frames[0].time, 2) for f in frames] == [round(0.02 * k, 2) for k in range(21)]
    st = dev.client.stats
    assert st.bad_messages == 0 and st.unknown == 0 and st.dropped == 0 and st.skipped["See"] > 0
    assert dev.time_gaps == 0 and dev.time_anomalies == 0
    # standing still at the rest pose on both feet: the pose estimate is upright at the rest height
    # (foot centre 0.375 m below the torso centre + 1 cm to the sole), not moving
    pose = frames[-1].pose
    assert pose.height == pytest.approx(0.385, abs=1e-4) and pose.tilt == pytest.approx(0.0, abs=1e-6)
    assert pose.stance in ("rf", "lf") and abs(pose.position[0]) + abs(pose.position[1]) < 1e-4
    assert frames[-1].contact == {"rf": True, "lf": True}
    assert frames[-1].foot_force["rf"][2] == pytest.approx(22.59)
    fs.stop()
    assert fs.errors == []


def test_closed_connection_is_a_one_line_error(fake_server) -> None:  # noqa: ANN001
    fs = fake_server(mode="sync", misbehave="close", misbehave_at=15)
    dev = _device(fs)
    _, err = run_bounded(lambda: _run(dev, 40))
    dev.close()
    assert isinstance(err, ServerClosed)
    msg = _one_line(err)
    assert "closed the connection" in msg and "after 15 message(s)" in msg and "mid-message" not in msg


def test_connection_closed_mid_message_is_a_one_line_error(fake_server) -> None:  # noqa: ANN001
    fs = fake_server(mode="sync", misbehave="truncated_frame", misbehave_at=15)
    dev = _device(fs)
    _, err = run_bounded(lambda: _run(dev, 40))
    dev.close()
    assert isinstance(err, ServerClosed)
    msg = _one_line(err)
    half = len(fs.sent[15].payload) // 2
    assert f"mid-message ({half} of {len(fs.sent[15].payload)} payload bytes)" in msg


def test_truncated_frame_then_silence_times_out_within_the_bound(fake_server) -> None:  # noqa: ANN001
    fs = fake_server(mode="sync", misbehave="truncated_stall", misbehave_at=15)
    dev = _device(fs)
    _, err = run_bounded(lambda: _run(dev, 40))
    dev.close()
    assert isinstance(err, ServerTimeout)
    assert "stuck mid-message" in _one_line(err)


@pytest.mark.parametrize("mode", ["sync", "realtime"])
def test_stalled_server_times_out_within_the_bound(fake_server, mode: str) -> None:  # noqa: ANN001
    fs = fake_server(mode=mode, misbehave="stall", misbehave_at=15)
    dev = _device(fs, mode=mode)
    _, err = run_bounded(lambda: _run(dev, 40))
    dev.close()
    assert isinstance(err, ServerTimeout)
    msg = _one_line(err)
    assert "no message from 127.0.0.1" in msg and "after 15 message(s)" in msg


def test_slow_drip_cannot_keep_the_client_waiting(fake_server) -> None:  # noqa: ANN001
    """One byte every 50 ms: each byte arrives in time, the message never does; the deadline is per message."""
    fs = fake_server(mode="sync", misbehave="slow_drip", misbehave_at=15)
    dev = _device(fs)
    _, err = run_bounded(lambda: _run(dev, 40))
    dev.close()
    assert isinstance(err, ServerTimeout) and "stuck mid-message" in _one_line(err)


def test_oversize_length_prefix_is_fatal_and_one_line(fake_server) -> None:  # noqa: ANN001
    fs = fake_server(mode="sync", misbehave="oversize", misbehave_at=15)
    dev = _device(fs)
    _, err = run_bounded(lambda: _run(dev, 40))
    dev.close()
    assert isinstance(err, ProtocolError)
    assert "length prefix 2147483647 exceeds the message limit of 262144 bytes" in _one_line(err)


@pytest.mark.parametrize("kind", ["truncated_sexp", "garbage"])
def test_one_bad_message_is_skipped_and_counted(fake_server, kind: str) -> None:  # noqa: ANN001
    fs = fake_server(mode="sync", misbehave=kind, misbehave_at=15)
    dev = _device(fs)
    frames, err = run_bounded(lambda: _run(dev, 30))
    dev.close()
    assert err is None
    assert dev.client.stats.bad_messages == 1
    assert "bad message #16" in dev.client.stats.last_error
    # the run went on: the server kept cycling (the bad message was answered with a bare (syn))
    times = [round(f.time, 2) for f in frames]
    assert times == sorted(times) and len(set(times)) == len(times)
    assert dev.time_gaps == 1        # the cycle whose perception was lost
    fs.stop()
    assert fs.errors == []


def test_bad_messages_in_a_row_end_in_a_one_line_error(fake_server) -> None:  # noqa: ANN001
    fs = fake_server(mode="sync", misbehave="garbage", misbehave_at=15, misbehave_count=5)
    dev = _device(fs)
    _, err = run_bounded(lambda: _run(dev, 40))
    dev.close()
    assert isinstance(err, ProtocolError)
    msg = _one_line(err)
    assert "bad message" in msg and "3 bad messages in a row" in msg and "at offset" in msg


def test_strict_client_raises_on_a_truncated_s_expression(fake_server) -> None:  # noqa: ANN001
    fs = fake_server(mode="sync", misbehave="truncated_sexp", misbehave_at=15)
    dev = _device(fs, strict=True)
    _, err = run_bounded(lambda: _run(dev, 30))
    dev.close()
    assert isinstance(err, ProtocolError)
    cut = len(fs.sent[15].payload)
    msg = _one_line(err)
    assert "(truncated?;" in msg and f"at offset {cut}" in msg


def test_unknown_predicates_are_skipped_and_counted(fake_server) -> None:  # noqa: ANN001
    fs = fake_server(mode="sync", misbehave="unknown_predicate", misbehave_at=15)
    dev = _device(fs)
    frames, err = run_bounded(lambda: _run(dev, 30))
    dev.close()
    assert err is None
    st = dev.client.stats
    assert st.unknown == 1 and st.skipped["XYZ"] == 1 and st.skipped["AgentState"] == 1
    assert st.bad_messages == 0 and dev.time_gaps == 0


def test_refused_connection_is_a_one_line_error() -> None:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()                          # nobody listens there now
    c = SimSparkClient(port=port, connect_timeout=1.0)
    _, err = run_bounded(c.connect)
    assert isinstance(err, ConnectFailed)
    assert f"cannot connect to 127.0.0.1:{port}" in _one_line(err)


def test_no_answer_to_scene_is_a_timeout(fake_server) -> None:  # noqa: ANN001
    fs = fake_server(mode="sync", misbehave="stall", misbehave_at=0)
    dev = _device(fs, startup_timeout=1.0)
    _, err = run_bounded(dev.start)
    dev.close()
    assert isinstance(err, ServerTimeout) and "after 0 message(s), last none yet" in _one_line(err)
