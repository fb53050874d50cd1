"""The networks a user can pick in the studio, loaded lazily and cached.

:class:`NetworkRegistry` maps display names to checkpoints and reloads a checkpoint when its
file changes (training rewrites it); each network sits behind a :class:`CachingPredictor`, so
that a threshold or cluster-count change re-plans without running the network again.
"""

from __future__ import annotations

import hashlib
import threading
from collections import OrderedDict
from pathlib import Path
from typing import Any

import numpy as np

from grasp_studio.predict import Predictor
from grasp_studio.studio import StudioError

# Display names of the networks, in dropdown order, and their checkpoint file stems.
NETWORKS: dict[str, str] = {"Res-U-Net": "resunet", "U-Net": "unet", "Encoder-decoder": "encdec"}


class CachingPredictor:
    """A :class:`~grasp_studio.predict.Predictor` that remembers its last few answers.

    A threshold or cluster-count change re-plans the same occupancy grid: the network is not
    run again. Anything else is delegated to the wrapped predictor.
    """

    def __init__(self, predictor: Predictor, *, capacity: int = 8) -> None:
        self.predictor = predictor
        self.capacity = capacity
        self._cache: OrderedDict[bytes, np.ndarray] = OrderedDict()
        self._lock = threading.Lock()
        # Per thread: each client's pipeline runs on its own worker, and one client's cache hit
        # must not be reported to another.
        self._last = threading.local()
        self.hits = 0
        self.misses = 0

    def __getattr__(self, name: str) -> Any:
        return getattr(self.predictor, name)

    @property
    def architecture(self) -> str:
        """Architecture name of the wrapped network."""
        return self.predictor.architecture

    def predict(self, occupancy: np.ndarray) -> np.ndarray:
        """Probabilities for ``occupancy``, from the cache when the same grid was seen."""
        grid = np.ascontiguousarray(occupancy)
        key = hashlib.blake2b(grid.tobytes(), digest_size=16).digest() + str(grid.shape).encode()
        with self._lock:
            if key in self._cache:
                self._cache.move_to_end(key)
                self.hits += 1
                self._last.cached = True
                return self._cache[key]
        probabilities = self.predictor.predict(grid)
        self._last.cached = False
        with self._lock:
            self.misses += 1
            self._cache[key] = probabilities
            while len(self._cache) > self.capacity:
                self._cache.popitem(last=False)
        return probabilities

    def last_answer_cached(self) -> bool:
        """Whether this thread's latest :meth:`predict` came from the cache."""
        return getattr(self._last, "cached", False)

    def clear(self) -> None:
        """Forget the cached answers (benchmarks measure the network, not the cache)."""
        with self._lock:
            self._cache.clear()

    def predict_batch(self, occupancy: np.ndarray) -> np.ndarray:
        """Batch prediction, each grid through :meth:`predict`'s cache."""
        return np.stack([self.predict(grid) for grid in np.asarray(occupancy)])


class NetworkRegistry:
    """The networks on offer: checkpoint paths by display name, loaded on first use.

    Args:
        checkpoints: Display name → checkpoint path; a missing file is listed as unavailable.
        device: Torch device for inference.
    """

    def __init__(self, checkpoints: dict[str, Path], *, device: str = "auto") -> None:
        self.checkpoints = dict(checkpoints)
        self.device = device
        self._loaded: dict[str, tuple[float, CachingPredictor]] = {}
        self._lock = threading.Lock()

    @classmethod
    def from_folder(cls, folder: Path, *, primary: Path | None = None) -> NetworkRegistry:
        """The three networks from ``folder/{resunet,unet,encdec}.safetensors``.

        Args:
            folder: Where the checkpoints live.
            primary: A checkpoint that replaces the Res-U-Net entry (``--checkpoint``).
        """
        checkpoints = {name: folder / f"{stem}.safetensors" for name, stem in NETWORKS.items()}
        if primary is not None:
            checkpoints["Res-U-Net"] = primary
        return cls(checkpoints)

    def available(self) -> list[str]:
        """Display names whose checkpoint file exists, in dropdown order."""
        return [name for name, path in self.checkpoints.items() if path.is_file()]

    def get(self, name: str) -> CachingPredictor:
        """The predictor for ``name``, (re)loaded if its file is new or was rewritten.

        Raises:
            StudioError: unknown name or missing file.
            grasp_studio.checkpoints.CheckpointError: a corrupt checkpoint.
        """
        path = self.checkpoints.get(name)
        if path is None:
            raise StudioError(f"unknown network {name!r}; choose one of {list(self.checkpoints)}")
        if not path.is_file():
            raise StudioError(f"{name}: checkpoint {path} does not exist (not trained yet?)")
        with self._lock:
            mtime = path.stat().st_mtime
            cached = self._loaded.get(name)
            if cached is None or cached[0] != mtime:
                predictor = Predictor.from_checkpoint(path, device=self.device)
                cached = (mtime, CachingPredictor(predictor))
                self._loaded[name] = cached
            return cached[1]
