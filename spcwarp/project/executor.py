"""Executors of the per-landmark work of a round (docs/scale-out.md): in this process, or Ray actors.

A round of the SPC loop (:func:`spcwarp.project.spc.run_round`) splits into per-landmark work (map
building and registration, :func:`spcwarp.project.spc.landmark_block`, one call per group of
``IterateSettings.group_size`` landmarks) and global work (the geometry solve, moving the maps,
draping the shape), which stays in the driver. An executor runs the groups and hands each result
back to the driver as it arrives (``done(task, result)``); the driver alone writes the catalog, one
transaction per result (:mod:`spcwarp.project.work`). Both executors call the same pure function on
the same inputs, so their results are bit for bit the same on the CPU, whichever worker ran a
group and however groups were bundled into tasks.

- :class:`LocalExecutor`: the groups one after the other in this process, on one device.
- :class:`RayExecutor`: one Ray actor per GPU that Ray sees (without GPUs: ``workers`` CPU actors,
  default 2). An actor keeps its Warp context, the images (read once from their files), the
  working shape with its BVHs and the device image stacks between the tasks of a round; a task is
  ``groups_per_task`` groups. Actors are restarted when their process dies and their tasks retried
  (``max_restarts``, ``max_task_retries``), so a lost worker costs time, not results. With
  ``address`` the executor joins a running cluster (``ray start --head`` elsewhere); without, it
  starts a local one (dashboard off) and stops it on :meth:`RayExecutor.close`.
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

from spcwarp.core.errors import SpcwarpError
from spcwarp.project.spc import (
    BlockResult,
    BlockTask,
    RoundImages,
    RoundInputs,
    landmark_block,
    run_blocks_local,
)

EXECUTORS = ("local", "ray")
"""Names of the executors (``spcwarp project iterate --executor``)."""


class LocalExecutor:
    """The groups one after the other in this process (the default, ``--executor local``).

    Parameters
    ----------
    device : Warp device, keyword-only (default: Warp's default)
    """

    def __init__(self, *, device: str | None = None) -> None:
        self.device = device

    def run_blocks(
        self,
        inputs: RoundInputs,
        tasks: Sequence[BlockTask],
        done: Callable[[BlockTask, BlockResult], None],
    ) -> None:
        """Run ``tasks``; ``done`` receives each result in task order."""
        run_blocks_local(inputs, tasks, done, device=self.device)

    def close(self) -> None:
        """Nothing to release."""

    def __enter__(self) -> LocalExecutor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class BlockWorker:
    """The state a Ray actor keeps between tasks: its device, the images, the round's shape and stacks.

    Made by :class:`RayExecutor` as a Ray actor; usable directly (tests, benchmarks).

    Parameters
    ----------
    device : Warp device of this worker (``"cuda:0"`` in an actor given one GPU, or ``"cpu"``)
    """

    def __init__(self, device: str = "cpu") -> None:
        from spcwarp.core.runtime import init, resolve_device

        init()
        self.device = resolve_device(device)
        self._pixels: dict[str, tuple[tuple[int, int], Any]] = {}
        self._round_key: str | None = None
        self._images: RoundImages | None = None
        self._shape: Any = None

    def pid(self) -> int:
        """The worker's process id."""
        return os.getpid()

    def describe(self) -> dict:
        """The worker's process id and device."""
        return {"pid": os.getpid(), "device": self.device}

    def _pixels_of(self, path: str) -> Any:
        from spcwarp.io.images import read_image

        st = os.stat(path)
        stamp = (st.st_size, st.st_mtime_ns)
        hit = self._pixels.get(path)
        if hit is None or hit[0] != stamp:
            hit = (stamp, read_image(path)[0])
            self._pixels[path] = hit
        return hit[1]

    def _round(self, inputs: RoundInputs) -> None:
        from spcwarp.core.mesh import TriangleMesh

        if self._round_key == inputs.key and self._images is not None:
            return
        pixels = [self._pixels_of(p) for p in inputs.image_paths] if inputs.image_paths else inputs.pixels
        self._images = RoundImages(pixels, inputs.metas, device=self.device)
        self._shape = TriangleMesh.coerce(inputs.shape)
        self._round_key = inputs.key

    def run(self, inputs: RoundInputs, tasks: Sequence[BlockTask]) -> list[BlockResult]:
        """The results of ``tasks`` (groups of one round), in order."""
        self._round(inputs)
        return [
            landmark_block(t.maps, t.indices, self._images, self._shape, context=inputs.context)
            for t in tasks
        ]


@dataclass(frozen=True)
class RaySettings:
    """How ``--executor ray`` runs.

    Attributes
    ----------
    address : str or None; default None
        A running cluster to join (``ray start --head`` prints it; ``"auto"``: the one on this machine).
        None: start a local cluster for the run (dashboard off) and stop it at the end.
    workers : int or None; default None
        Actors: None = one per GPU Ray sees, or 2 CPU actors without GPUs.
    device : str or None; default None
        ``"cpu"``: CPU actors even where there are GPUs; None or ``"cuda..."``: GPU actors where Ray
        sees GPUs.
    groups_per_task : int >= 1; default 1
        Landmark groups per task (larger: fewer round trips; results do not change).
    in_flight : int >= 1; default 2
        Tasks queued per actor (the next is ready when one finishes).
    max_restarts, max_task_retries : int; default 4, 4
        Restarts of a dead actor, retries of its tasks (-1: without limit).
    """

    address: str | None = None
    workers: int | None = None
    device: str | None = None
    groups_per_task: int = 1
    in_flight: int = 2
    max_restarts: int = 4
    max_task_retries: int = 4

    def __post_init__(self) -> None:
        if self.workers is not None and int(self.workers) < 1:
            raise SpcwarpError(f"--workers must be >= 1, got {self.workers}")
        if int(self.groups_per_task) < 1 or int(self.in_flight) < 1:
            raise SpcwarpError("groups_per_task and in_flight must be >= 1")


class RayExecutor:
    """The groups on Ray actors, one per GPU (or CPU workers); see the module docstring.

    Parameters
    ----------
    settings : RaySettings, optional
    on_result : callable ``(finished, total)``, keyword-only; called in the driver after each result
        (progress; the fault tests use it to strike in the middle of a round)

    Raises
    ------
    SpcwarpError
        When Ray is not installed (the ``ray`` extra) or the cluster cannot be reached.
    """

    def __init__(
        self, settings: RaySettings | None = None, *, on_result: Callable[[int, int], None] | None = None
    ):
        try:
            import ray
        except ImportError:
            raise SpcwarpError(
                "--executor ray needs Ray: pip install 'spcwarp[ray]' (or pip install ray)"
            ) from None
        self.settings = settings or RaySettings()
        self.on_result = on_result
        self._ray = ray
        self._started = False
        cfg = self.settings
        if not ray.is_initialized():
            os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
            kw: dict = {"include_dashboard": False, "log_to_driver": False}
            if cfg.address:
                _check_reachable(cfg.address)
            try:
                if cfg.address:
                    ray.init(address=cfg.address, **kw)
                else:
                    ray.init(**kw)
                    self._started = True
            except (ConnectionError, RuntimeError, ValueError) as exc:
                raise SpcwarpError(f"--executor ray: cannot reach the Ray cluster ({exc})") from None
        gpus = int(ray.cluster_resources().get("GPU", 0))
        use_gpu = gpus > 0 and not (cfg.device or "").startswith("cpu")
        n = int(cfg.workers) if cfg.workers is not None else (gpus if use_gpu else 2)
        actor = ray.remote(BlockWorker).options(
            num_gpus=1 if use_gpu else 0,
            num_cpus=1,
            max_restarts=cfg.max_restarts,
            max_task_retries=cfg.max_task_retries,
        )
        dev = "cuda:0" if use_gpu else "cpu"  # an actor sees only its own GPU, as cuda:0
        self.actors = [actor.remote(dev) for _ in range(n)]
        self.kind = "gpu" if use_gpu else "cpu"

    def workers(self) -> list[dict]:
        """``pid`` and ``device`` of every actor."""
        return self._ray.get([a.describe.remote() for a in self.actors])

    def run_blocks(
        self,
        inputs: RoundInputs,
        tasks: Sequence[BlockTask],
        done: Callable[[BlockTask, BlockResult], None],
    ) -> None:
        """Run ``tasks`` on the actors; ``done`` receives each result in the driver as it arrives."""
        ray = self._ray
        if not tasks:
            return
        shared = inputs.for_workers()
        if not shared.key:
            shared = replace(shared, key=uuid.uuid4().hex)
        ref = ray.put(shared)
        k = int(self.settings.groups_per_task)
        bundles = [list(tasks[i : i + k]) for i in range(0, len(tasks), k)]
        queue = list(reversed(bundles))
        flying: dict[Any, tuple[int, list[BlockTask]]] = {}

        def submit(a: int) -> None:
            bundle = queue.pop()
            flying[self.actors[a].run.remote(ref, bundle)] = (a, bundle)

        for _ in range(int(self.settings.in_flight)):
            for a in range(len(self.actors)):
                if queue:
                    submit(a)
        finished = 0
        while flying:
            ready, _ = ray.wait(list(flying), num_returns=1)
            a, bundle = flying.pop(ready[0])
            try:
                results = ray.get(ready[0])
            except ray.exceptions.RayError as exc:
                raise SpcwarpError(f"--executor ray: a task failed after its retries ({exc})") from None
            for task, result in zip(bundle, results, strict=True):
                done(task, result)
                finished += 1
            if self.on_result is not None:
                self.on_result(finished, len(tasks))
            if queue:
                submit(a)

    def close(self) -> None:
        """Release the actors; stop the local cluster when this executor started it."""
        ray = self._ray
        for a in getattr(self, "actors", []):
            try:
                ray.kill(a)
            except Exception:  # noqa: BLE001 - an actor that is gone already
                pass
        self.actors = []
        if self._started:
            ray.shutdown()
            self._started = False

    def __enter__(self) -> RayExecutor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _check_reachable(address: str, timeout_s: float = 5.0) -> None:
    """A ``host:port`` address must accept a TCP connection (Ray itself waits minutes on a wrong one)."""
    import socket

    text = address.removeprefix("ray://")
    host, sep, port = text.rpartition(":")
    if not sep or not port.isdigit():
        return  # "auto" and other forms are Ray's business
    try:
        with socket.create_connection((host or "127.0.0.1", int(port)), timeout=timeout_s):
            pass
    except OSError as exc:
        raise SpcwarpError(
            f"--address {address}: no Ray cluster answers there ({exc.strerror or exc})"
        ) from None


def make_executor(
    name: str = "local",
    *,
    device: str | None = None,
    address: str | None = None,
    workers: int | None = None,
    groups_per_task: int = 1,
) -> LocalExecutor | RayExecutor:
    """The executor called ``name`` (:data:`EXECUTORS`), for ``spcwarp project iterate``.

    Parameters
    ----------
    name : ``"local"`` or ``"ray"``
    device : Warp device (local), or ``"cpu"`` to keep Ray actors off the GPUs, keyword-only
    address, workers, groups_per_task : Ray only (:class:`RaySettings`), keyword-only

    Returns
    -------
    LocalExecutor or RayExecutor (use it as a context manager, or call ``close``)
    """
    if name not in EXECUTORS:
        raise SpcwarpError(f"--executor must be one of {', '.join(EXECUTORS)}, got {name!r}")
    if name == "local":
        if address is not None or workers is not None:
            raise SpcwarpError("--address and --workers need --executor ray")
        return LocalExecutor(device=device)
    return RayExecutor(
        RaySettings(address=address, workers=workers, device=device, groups_per_task=groups_per_task)
    )
