"""Pseudo-labelling on a local Ray cluster of two workers, one of them killed mid-run: the
outputs are complete and byte for byte those of `epiflow distill-data`, and the cluster talks to
the loopback address alone."""

import filecmp
import ipaddress
import os
import signal
import time
from pathlib import Path

import pytest

# The test cluster lives on the loopback address alone: Ray takes the node's address from the
# machine unless told it is a single-machine cluster (read when ray is imported, and inherited by
# every process it starts), and it sends no usage statistics.
os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "0"
os.environ["RAY_USAGE_STATS_ENABLED"] = "0"
import ray  # noqa: E402

import epiflow.distributed as distributed  # noqa: E402


def descendants(root: int) -> set:
    parent = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                parent[int(d.name)] = int((d / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                pass
    out, frontier = set(), {root}
    while frontier:
        frontier = {p for p, pp in parent.items() if pp in frontier and p not in out}
        out |= frontier
    return out


def cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""


def peers(pids: set) -> list:
    """The remote addresses of every TCP and UDP socket the processes hold (listeners excluded)."""
    inodes = set()
    for pid in pids:
        try:
            for fd in Path(f"/proc/{pid}/fd").iterdir():
                link = os.readlink(fd)
                if link.startswith("socket:["):
                    inodes.add(link[8:-1])
        except OSError:
            pass
    found = []
    for table in ("tcp", "tcp6", "udp", "udp6"):
        for line in Path(f"/proc/net/{table}").read_text().splitlines()[1:]:
            f = line.split()
            if f[9] not in inodes:
                continue
            host = bytes.fromhex(f[2].split(":")[0])
            # /proc holds the address as 32-bit words in the host's order (little-endian here).
            raw = b"".join(host[i:i + 4][::-1] for i in range(0, len(host), 4))
            addr = ipaddress.ip_address(raw)
            if not addr.is_unspecified:
                found.append((table, addr))
    return found


def is_loopback(addr) -> bool:
    return addr.is_loopback or (addr.version == 6 and addr.ipv4_mapped is not None and addr.ipv4_mapped.is_loopback)


@pytest.fixture
def cluster():
    ray.init(num_cpus=2, _node_ip_address="127.0.0.1", include_dashboard=False, log_to_driver=False)
    try:
        yield
    finally:
        ray.shutdown()


def tree(root: Path) -> list:
    return sorted(str(p.relative_to(root)) for p in root.rglob("*"))


def test_a_killed_worker_loses_nothing_and_the_outputs_are_distill_datas(cluster, synth_pairs, cli, tmp_path):
    cli("distill-data", "--pairs", synth_pairs, "--out", tmp_path / "cli")
    killed, seen = [], []

    def on_progress(p: distributed.Progress):
        seen.append(p)
        procs = descendants(os.getpid())
        bad = [a for _, a in peers(procs | {os.getpid()}) if not is_loopback(a)]
        assert not bad, f"the cluster talks to {bad}"
        if killed:
            return
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline:
            busy = [pid for pid in procs if cmdline(pid).startswith("ray::_label_task")]
            if busy:
                os.kill(busy[0], signal.SIGKILL)
                killed.append(busy[0])
                return
            time.sleep(0.01)
            procs = descendants(os.getpid())

    out = tmp_path / "ray"
    s = distributed.label(synth_pairs, out, progress=on_progress)
    assert killed, "no worker was running a pair when the first one finished"
    assert s.labelled == 6 and s.kept == 0 and [p.done for p in seen] == [1, 2, 3, 4, 5, 6]
    # Every file, and nothing else (no temporary of the killed worker), byte for byte.
    assert tree(out) == tree(tmp_path / "cli")
    for rel in tree(out):
        if (out / rel).is_file():
            assert filecmp.cmp(out / rel, tmp_path / "cli" / rel, shallow=False), rel

    # Resumed: nothing to do.
    again = distributed.label(synth_pairs, out, progress=False)
    assert (again.labelled, again.kept) == (0, 6)
    # A run killed while writing: a torn last manifest line and a pair's files lost are redone.
    manifest = out / "manifest-0000-of-0001.jsonl"
    text = manifest.read_text()
    manifest.write_text(text[: len(text) - 40])
    (out / "000003" / "frame1" / "confidence.png").unlink()
    redo = distributed.label(synth_pairs, out, progress=False)
    assert (redo.labelled, redo.kept) == (2, 4)  # the torn pair 5 and the lost pair 3
    assert filecmp.cmp(manifest, tmp_path / "cli" / "manifest-0000-of-0001.jsonl", shallow=False)
    assert tree(out) == tree(tmp_path / "cli")


def test_bad_settings_fail_before_any_task_and_a_failed_pair_is_named(cluster, tmp_path, synth_pairs):
    with pytest.raises(ValueError, match="unknown field `smoth1`"):
        distributed.label(synth_pairs, tmp_path / "o", smoth1=0.1)
    with pytest.raises(ValueError, match="no image pairs"):
        (tmp_path / "empty").mkdir()
        distributed.label(tmp_path / "empty", tmp_path / "o")
    bad = tmp_path / "bad" / "scene"
    bad.mkdir(parents=True)
    (bad / "frame_0001.png").write_bytes((synth_pairs / "000000" / "frame1.png").read_bytes())
    (bad / "frame_0002.png").write_bytes(b"\x89PNG\r\n\x1a\nbroken")
    with pytest.raises(RuntimeError, match="1 pairs failed .* scene/frame_0001__frame_0002: .*frame_0002.png"):
        distributed.label(tmp_path / "bad", tmp_path / "o2", progress=False, preset="fast")
    assert (tmp_path / "o2" / "manifest-0000-of-0001.jsonl").read_text() == ""
