"""Pseudo-labels for a tree of frames on a Ray cluster: ``epiflow distill-data``, spread out.

Each pair is one Ray task, which labels it into the output tree as ``distill-data`` does (each
file whole) and returns its manifest line. The driver writes the manifest in ``distill-data``'s
order, a line as soon as every pair before it is done, so that the run's outputs (flows, masks,
confidences and ``manifest-0000-of-0001.jsonl``) are byte for byte those of one
``epiflow distill-data --pairs PAIRS --out OUT`` with the same settings, however the tasks were
spread and whichever were retried.

- A task whose worker dies (a killed process, a lost node) is run again by Ray, up to
  ``max_retries`` times; its half-written temporaries are swept at the end.
- A pair that fails for a reason of its own (an unreadable frame) is reported and left out of
  the manifest, as ``distill-data`` does; the run raises at its end, naming it.
- A resumed run (the default) skips the pairs the manifest lists whose four files exist; the
  driver can itself be killed and started again.

On a cluster, every node needs the same Python with ``pip install ./python[ray]`` (the same
epiflow version), and the frames and the output folder on a shared filesystem at the same path
on every node. Start the head with ``ray start --head --port 6379``, each other node with
``ray start --address HEAD:6379``, then run on any node::

    python -m epiflow.distributed --pairs /shared/frames --out /shared/labels --address auto

or, from Python, ``epiflow.distributed.label("/shared/frames", "/shared/labels")`` after
``ray.init(address="auto")``.
"""

from __future__ import annotations

import json
import os
import sys
import time
from dataclasses import dataclass
from typing import Any, Callable, Dict, List, Optional, Union

from . import Pair, Teacher, _epiflow, discover

PathLike = Union[str, "os.PathLike[str]"]

# One teacher per worker process and settings: the network is decoded once, not once a pair.
_TEACHERS: Dict[str, Teacher] = {}


def _label_task(key: str, pair: Pair, out: str) -> str:
    teacher = _TEACHERS.get(key)
    if teacher is None:
        spec = json.loads(key)
        teacher = Teacher(init=spec["init"], model=spec["model"], threads=spec["threads"], **spec["settings"])
        _TEACHERS[key] = teacher
    return teacher.label_pair(pair, out)


@dataclass(frozen=True)
class Progress:
    """Where a run stands, as the driver reports it after each pair."""

    #: Pairs in the manifest (kept from before, or labelled now).
    done: int
    #: Pairs of the run.
    total: int
    #: Pairs that failed so far.
    failed: int
    #: The pair just finished.
    pair: str
    #: Seconds since the run started.
    seconds: float


@dataclass(frozen=True)
class Summary:
    """What a run did."""

    #: The manifest written.
    manifest: str
    #: Pairs labelled by this run.
    labelled: int
    #: Pairs a resumed run found done.
    kept: int
    #: Seconds of the run.
    seconds: float


def _print_progress(p: Progress) -> None:
    rate = (p.done / p.seconds) if p.seconds > 0 else 0.0
    print(f"epiflow: {p.done}/{p.total} pairs ({p.failed} failed), {p.seconds:.0f} s, {rate:.2f} pairs/s: {p.pair}",
          file=sys.stderr, flush=True)


def label(pairs: PathLike, out: PathLike, *, preset: str = "default", init: Optional[PathLike] = None,
          model: Optional[PathLike] = None, cpus_per_task: int = 1, max_retries: int = 3, resume: bool = True,
          max_in_flight: Optional[int] = None, progress: Union[bool, Callable[[Progress], Any]] = True,
          **settings: Any) -> Summary:
    """Labels every pair under ``pairs`` into ``out`` on the Ray cluster this process is
    connected to (``ray.init`` is called with no address if it was not).

    Args:
        pairs: the folder of frames (searched recursively, as ``distill-data --pairs``).
        out: the output folder (as ``distill-data --out``).
        preset, init, model, settings: the solver's, as for :func:`epiflow.flow`; ``init`` is
            ``None``/``"net"``, ``"zero"`` or a flow file.
        cpus_per_task: CPUs Ray reserves for each task, and the solver's threads in it.
        max_retries: how many times Ray runs again a task whose worker died.
        resume: keep the pairs the manifest already lists (False: label every pair again).
        max_in_flight: tasks submitted and not yet written at any time (default: 4 per CPU of
            the cluster); it bounds the driver's memory on a tree of millions of pairs.
        progress: True prints a line per pair to stderr, False nothing; a callable gets a
            :class:`Progress` after each pair.

    Returns:
        A :class:`Summary`. Raises ``RuntimeError`` at the end if any pair failed (the
        manifest then holds the others, and a resumed run tries the failed ones again).
    """
    try:
        import ray
    except ImportError as e:  # pragma: no cover - the message is the point
        raise ImportError("epiflow.distributed needs Ray: pip install 'ray>=2.9' (or ./python[ray])") from e
    if init is not None and not isinstance(init, (str, os.PathLike)):
        raise TypeError("init is None, \"net\", \"zero\" or a flow file for a tree of pairs")
    if cpus_per_task < 1 or max_retries < 0:
        raise ValueError("cpus_per_task must be ≥ 1 and max_retries ≥ 0")
    # The settings are checked here, before any task is sent: a bad name fails at once.
    key = json.dumps({"settings": {"preset": preset, **settings}, "init": None if init is None else os.fspath(init),
                      "model": None if model is None else os.fspath(model), "threads": cpus_per_task}, sort_keys=True)
    spec = json.loads(key)
    Teacher(init=spec["init"], model=spec["model"], **spec["settings"])
    out = os.path.abspath(os.fspath(out))
    todo = discover(pairs)
    if not todo:
        raise ValueError(f"{os.fspath(pairs)}: no image pairs found")
    os.makedirs(out, exist_ok=True)
    manifest = os.path.join(out, _epiflow.manifest_name(0, 1))
    kept = _epiflow.finished(manifest, out) if resume else []
    # The manifest is rewritten whole with the entries that stand, then appended to.
    _epiflow.write_text(manifest, "".join(line + "\n" for _, line in kept))
    done_ids = {i for i, _ in kept}
    order = {p.id: k for k, p in enumerate(todo)}
    lines = dict(kept)
    todo = [p for p in todo if p.id not in done_ids]
    report = _print_progress if progress is True else (progress or None)

    if not ray.is_initialized():
        ray.init()
    window = max_in_flight or max(2, 4 * int(ray.cluster_resources().get("CPU", 1)))
    task = ray.remote(_label_task).options(num_cpus=cpus_per_task, max_retries=max_retries, retry_exceptions=False)
    key_ref = ray.put(key)

    t0 = time.monotonic()
    pending: Dict[Any, int] = {}
    results: Dict[int, Any] = {}
    failures: List[tuple] = []
    submitted = written = 0
    with open(manifest, "a", encoding="utf-8") as f:
        while written < len(todo):
            while submitted < len(todo) and len(pending) + len(results) < window:
                pending[task.remote(key_ref, todo[submitted], out)] = submitted
                submitted += 1
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                k = pending.pop(ref)
                try:
                    results[k] = ray.get(ref)
                except Exception as e:  # a pair's own error, or a worker that died max_retries times
                    results[k] = e
            # In order: the manifest is a prefix of distill-data's at every moment.
            while written in results:
                r = results.pop(written)
                pair = todo[written]
                if isinstance(r, str):
                    lines[pair.id] = r
                    f.write(r + "\n")
                    f.flush()
                    os.fsync(f.fileno())
                else:
                    failures.append((pair.id, _reason(r)))
                written += 1
                if report:
                    report(Progress(done=len(kept) + written - len(failures), total=len(kept) + len(todo),
                                    failed=len(failures), pair=pair.id, seconds=time.monotonic() - t0))
    if kept:
        # A resumed run appended after the pairs it kept: the manifest is put back in the pairs'
        # order, as one run from the start writes it.
        _epiflow.write_text(manifest, "".join(lines[i] + "\n" for i in sorted(lines, key=order.__getitem__)))
    _epiflow.sweep(out)
    if failures:
        raise RuntimeError(f"{len(failures)} pairs failed (a resumed run tries them again): first {failures[0][0]}: "
                           f"{failures[0][1]}")
    return Summary(manifest=manifest, labelled=len(todo), kept=len(kept), seconds=time.monotonic() - t0)


def _reason(e: BaseException) -> str:
    cause = getattr(e, "cause", None)
    return str(cause if cause is not None else e).strip().splitlines()[-1]


def main(argv: Optional[List[str]] = None) -> int:
    """``python -m epiflow.distributed``: the command-line face of :func:`label`."""
    import argparse

    p = argparse.ArgumentParser(prog="python -m epiflow.distributed",
                                description="Pseudo-labels for a tree of frames on a Ray cluster "
                                            "(the outputs of epiflow distill-data)")
    p.add_argument("--pairs", required=True, help="folder of frames (searched recursively)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--address", default=None, help="Ray cluster address (auto: the local node's cluster; "
                                                   "default: start a cluster on this machine)")
    p.add_argument("--preset", default="default", choices=["default", "fast"])
    p.add_argument("--init", default=None, help="net (default), zero or a flow file")
    p.add_argument("--model", default=None, help="network weights for --init net")
    p.add_argument("--cpus-per-task", type=int, default=1)
    p.add_argument("--max-retries", type=int, default=3)
    p.add_argument("--no-resume", action="store_true", help="label every pair again")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="a solver setting, named as refine's flag with _ for - (VALUE is JSON, or text)")
    p.add_argument("-q", "--quiet", action="store_true")
    a = p.parse_args(argv)
    settings: Dict[str, Any] = {}
    for s in a.set:
        name, sep, value = s.partition("=")
        if not sep:
            p.error(f"--set {s}: expected NAME=VALUE")
        try:
            settings[name.replace("-", "_")] = json.loads(value)
        except json.JSONDecodeError:
            settings[name.replace("-", "_")] = value
    import ray

    ray.init(address=a.address)
    try:
        s = label(a.pairs, a.out, preset=a.preset, init=a.init, model=a.model, cpus_per_task=a.cpus_per_task,
                  max_retries=a.max_retries, resume=not a.no_resume, progress=not a.quiet, **settings)
    except (ValueError, TypeError, OSError, RuntimeError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    finally:
        ray.shutdown()
    if not a.quiet:
        print(f"epiflow: labelled {s.labelled} pairs ({s.kept} kept) in {s.seconds:.0f} s; manifest {s.manifest}",
              file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
