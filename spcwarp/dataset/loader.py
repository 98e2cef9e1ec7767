"""Reading a dataset made by ``spcwarp dataset make``: samples as numpy arrays with their metadata.

:func:`open` reads ``DS/dataset.json`` and ``DS/index.jsonl`` (no image is read until a sample is
asked for); a :class:`Dataset` is a sequence of :class:`Sample` (image, truth layers, index record),
:meth:`Dataset.filter` selects views by kind, incidence and range, and :meth:`Dataset.torch` wraps it
as a ``torch.utils.data.Dataset`` when PyTorch is installed (it is not a dependency).
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from spcwarp.core.errors import InputFileError, SpcwarpError
from spcwarp.io.dataset import INDEX_NAME, read_index, read_manifest
from spcwarp.io.images import read_image_raw, read_truth

__all__ = ["Dataset", "Sample", "open"]


@dataclass
class Sample:
    """One view of a dataset.

    Attributes
    ----------
    image : (H, W) array, DN in the stored dtype (uint16 for integer sensors)
    truth : dict of str -> array, the truth layers read (see :mod:`spcwarp.render.raycast`: ``range``
        metres, angles in radians, ``point`` float64 metres in the body frame, masks bool)
    meta : dict, the view's index record (body, kind, camera intrinsics ``K`` in pixels and pose in the
        body frame, Sun direction, time, photometric model, sensor, seeds, summary angles in degrees)
    """

    image: np.ndarray
    truth: dict[str, np.ndarray] = field(repr=False)
    meta: dict = field(repr=False)


def _within(value, bounds) -> bool:
    if bounds is None:
        return True
    lo, hi = bounds
    if value is None:
        return False
    return (lo is None or value >= lo) and (hi is None or value <= hi)


class Dataset(Sequence):
    """The views of a dataset folder, in index order (a sequence of :class:`Sample`).

    Parameters
    ----------
    root : path of the dataset folder
    records : list of dict, the index records (all, or a filtered subset)
    manifest : dict, ``dataset.json``
    layers : sequence of str or None, truth layers read per sample (None: all; ``()``: none)
    """

    def __init__(self, root: Path, records: list[dict], manifest: dict, layers: Sequence[str] | None = None):
        self.root = Path(root)
        self.records = list(records)
        self.manifest = manifest
        self.layers = None if layers is None else tuple(layers)

    def __len__(self) -> int:
        return len(self.records)

    def __getitem__(self, i):  # type: ignore[override]
        if isinstance(i, slice):
            return Dataset(self.root, self.records[i], self.manifest, self.layers)
        rec = self.records[int(i)]
        image = read_image_raw(self.root / rec["image"])
        if self.layers == ():
            truth: dict[str, np.ndarray] = {}
        else:
            truth = read_truth(self.root / rec["image"], layers=self.layers)
        return Sample(image=image, truth=truth, meta=rec)

    def __iter__(self) -> Iterator[Sample]:
        for i in range(len(self)):
            yield self[i]

    def __repr__(self) -> str:
        return f"Dataset({self.root}, {len(self)} views)"

    def filter(
        self,
        *,
        kind: str | Sequence[str] | None = None,
        incidence: tuple[float | None, float | None] | None = None,
        range: tuple[float | None, float | None] | None = None,  # noqa: A002 - the issue's word
        body: str | Sequence[str] | None = None,
    ) -> Dataset:
        """The views that pass every given filter (bounds inclusive; None leaves a side open).

        Parameters
        ----------
        kind : str or sequence of str, body kinds to keep
        incidence : (min, max) degrees, on the view's median Sun incidence over its visible pixels
            (``incidence_deg`` of the index)
        range : (min, max) metres, on the median camera-to-surface distance over the visible pixels
            (``range_m``)
        body : str or sequence of str, body ids (``body_0000``) to keep

        Returns
        -------
        Dataset (same root and layers)
        """
        kinds = {kind} if isinstance(kind, str) else set(kind) if kind is not None else None
        bodies = {body} if isinstance(body, str) else set(body) if body is not None else None
        keep = [
            r
            for r in self.records
            if (kinds is None or r["kind"] in kinds)
            and (bodies is None or r["body"] in bodies)
            and _within(r.get("incidence_deg"), incidence)
            and _within(r.get("range_m"), range)
        ]
        return Dataset(self.root, keep, self.manifest, self.layers)

    def with_layers(self, layers: Sequence[str] | None) -> Dataset:
        """The same views, reading only ``layers`` (None: all, ``()``: none) per sample."""
        return Dataset(self.root, self.records, self.manifest, layers)

    def torch(self, transform=None) -> Any:
        """A ``torch.utils.data.Dataset`` over these views (needs PyTorch; not a spcwarp dependency).

        Each item is ``{"image": float32 tensor (1, H, W) DN, LAYER: tensor (C, H, W) or (1, H, W),
        "meta": the index record}``; float64 layers become float32 tensors and masks bool tensors.
        ``transform`` (optional) is applied to that dict.

        Raises
        ------
        SpcwarpError
            When PyTorch is not importable.
        """
        try:
            import torch
            from torch.utils.data import Dataset as _TorchDataset
        except ImportError:
            raise SpcwarpError("Dataset.torch: PyTorch is not installed (pip install torch)") from None

        parent = self

        class _Views(_TorchDataset):
            def __len__(self) -> int:
                return len(parent)

            def __getitem__(self, i: int) -> dict:
                s = parent[i]
                item: dict = {"image": torch.from_numpy(s.image.astype(np.float32)[None]), "meta": s.meta}
                for k, a in s.truth.items():
                    a = a.astype(np.float32) if a.dtype == np.float64 else a
                    a = a[None] if a.ndim == 2 else np.moveaxis(a, 2, 0)
                    item[k] = torch.from_numpy(np.ascontiguousarray(a))
                return transform(item) if transform is not None else item

        return _Views()


def open(path: str | os.PathLike, *, layers: Sequence[str] | None = None) -> Dataset:  # noqa: A001
    """Open a finished dataset folder.

    Parameters
    ----------
    path : the dataset folder (``spcwarp dataset make --out``)
    layers : sequence of str, optional, keyword-only; truth layers read per sample (None: all,
        ``()``: none)

    Returns
    -------
    Dataset

    Raises
    ------
    InputFileError
        When the folder is not a finished dataset, or its index is bad or disagrees with the manifest.

    Examples
    --------
    >>> import pathlib, tempfile
    >>> import spcwarp.dataset
    >>> from spcwarp.dataset.make import DatasetSettings, make_dataset
    >>> s = DatasetSettings(bodies=1, views=2, image_size=(16, 16), kinds=("terrain",), terrain_cells=16)
    >>> ds = make_dataset(pathlib.Path(tempfile.mkdtemp()) / "ds", s, device="cpu").path
    >>> data = spcwarp.dataset.open(ds)
    >>> len(data), data[0].image.shape, data[0].meta["kind"], data[0].truth["range"].dtype
    (2, (16, 16), 'terrain', dtype('float32'))
    >>> len(data.filter(kind="rubble-pile")), len(data.filter(incidence=(0, 90)))
    (0, 2)
    """
    root = Path(path)
    manifest = read_manifest(root)
    records = read_index(root / manifest.get("index", INDEX_NAME))
    n = manifest.get("counts", {}).get("views")
    if n is not None and n != len(records):
        raise InputFileError(str(root / INDEX_NAME), f"{len(records)} views, the manifest says {n}")
    return Dataset(root, records, manifest, layers)
