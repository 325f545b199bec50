"""Occupancy-grid maps for the range-sensor grid world (paper Sec. V-A, Fig. 5 and Fig. 7).

A map is a bool tensor ``[H, W]`` indexed ``map[y, x]``; ``True`` is an obstacle ("black grid"),
``False`` free space. The paper's world is ``H x W = 400 x 600``. Coordinates: ``x`` is the column,
``y`` the row, **row 0 at the bottom** (y points up, as in a plot with ``origin="lower"``). Image
files store the top row first, so :func:`load_map` and :func:`save_map_png` flip rows; a PNG then
looks exactly like the rendering.

Shipped maps (``envs/data/maps/*.png``, 1-bit pictures of a few KB): ``"sparse"`` and
``"clustered"`` (Fig. 7(a) and 7(b) analogues), made by :func:`generate_map` with seeds 0 and 1.
User maps: ``.png``/``.jpg`` images (dark pixels, luminance < 0.5, are obstacles; fully
transparent pixels are free), ``.npy``/``.npz`` arrays (bool or 0/1 values), or ``.txt`` ASCII art
(``#`` obstacle, ``.`` free, one line per row, top row first).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch

MAP_DIR = Path(__file__).resolve().parent / "data" / "maps"
BUILTIN_MAPS = ("sparse", "clustered")
MIN_SIDE = 8


def validate_map(grid, name: str = "map") -> torch.Tensor:
    """Check a map and return it as a contiguous bool tensor ``[H, W]``.

    Accepts a bool tensor/array, or an integer/float one whose values are all 0 or 1. Raises
    ``TypeError`` for a wrong type/dtype and ``ValueError`` for a wrong rank, a side shorter than
    ``MIN_SIDE`` cells, NaN, values other than 0/1, or a map without a free cell.
    """
    if isinstance(grid, np.ndarray):
        grid = torch.from_numpy(np.ascontiguousarray(grid))
    if not isinstance(grid, torch.Tensor):
        raise TypeError(f"{name} must be a torch.Tensor or numpy array, got {type(grid).__name__}")
    if grid.ndim != 2:
        raise ValueError(f"{name} must be 2-D [H, W], got shape {tuple(grid.shape)}")
    if min(grid.shape) < MIN_SIDE:
        raise ValueError(f"{name} must be at least {MIN_SIDE} x {MIN_SIDE} cells, got {tuple(grid.shape)}")
    if grid.is_complex():
        raise TypeError(f"{name} must be bool or real, got dtype {grid.dtype}")
    if grid.dtype != torch.bool:
        if grid.is_floating_point() and torch.isnan(grid).any():
            raise ValueError(f"{name} contains NaN")
        bad = (grid != 0) & (grid != 1)
        if bad.any():
            y, x = (int(i) for i in bad.nonzero()[0])
            raise ValueError(
                f"{name} values must be 0/1 (or bool); got {grid[y, x].item()} at row {y}, column {x}"
            )
        grid = grid != 0
    if bool(grid.all()):
        raise ValueError(f"{name} has no free cell (all {grid.numel()} cells are obstacles)")
    return grid.contiguous()


def _image_to_grid(img: np.ndarray, path) -> np.ndarray:
    img = np.asarray(img, dtype=np.float64)
    if img.dtype.kind == "f" and img.size and img.max() > 1.0:
        img = img / 255.0
    if img.ndim == 2:
        lum, alpha = img, None
    elif img.ndim == 3 and img.shape[2] in (1, 3, 4):
        rgb = img[..., :3] if img.shape[2] >= 3 else img[..., :1]
        lum = rgb @ np.array([0.299, 0.587, 0.114]) if rgb.shape[2] == 3 else rgb[..., 0]
        alpha = img[..., 3] if img.shape[2] == 4 else None
    else:
        raise ValueError(f"map image {path} must be grayscale, RGB or RGBA, got array shape {img.shape}")
    occ = lum < 0.5
    if alpha is not None:
        occ &= alpha > 0
    return occ[::-1].copy()  # top row first in the file -> row 0 at the bottom


def load_map(path: str | os.PathLike) -> torch.Tensor:
    """Load a user map (``.png``/``.jpg``, ``.npy``, ``.npz``, ``.txt``) as a bool tensor ``[H, W]``.

    Raises ``FileNotFoundError`` for a missing file and ``ValueError`` for an unknown extension, an
    unreadable file or a malformed map (see :func:`validate_map`). Arrays (``.npy``/``.npz``) are
    taken as ``map[y, x]`` with row 0 at the bottom (no flip); images and text are flipped.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"map file {str(path)!r} does not exist")
    ext = path.suffix.lower()
    try:
        if ext in (".png", ".jpg", ".jpeg", ".bmp", ".gif"):
            import matplotlib.image as mpimg

            grid = _image_to_grid(mpimg.imread(path), path)
        elif ext == ".npy":
            grid = np.load(path, allow_pickle=False)
        elif ext == ".npz":
            with np.load(path, allow_pickle=False) as z:
                keys = list(z.keys())
                if "map" in keys:
                    grid = z["map"]
                elif len(keys) == 1:
                    grid = z[keys[0]]
                else:
                    raise ValueError(f"map file {path} holds arrays {keys}; name one of them 'map'")
        elif ext == ".txt":
            grid = _parse_ascii(path.read_text(), path)
        else:
            raise ValueError(f"map file {path}: unknown extension {ext!r} (use .png, .npy, .npz or .txt)")
    except ValueError:
        raise
    except Exception as e:  # corrupted file: name it
        raise ValueError(f"map file {path} could not be read: {e}") from e
    return validate_map(grid, name=f"map {path.name}")


def _parse_ascii(text: str, path) -> np.ndarray:
    lines = [ln.rstrip("\r") for ln in text.splitlines() if ln.strip()]
    if not lines:
        raise ValueError(f"map file {path} is empty")
    widths = {len(ln) for ln in lines}
    if len(widths) != 1:
        raise ValueError(f"map file {path}: rows have different lengths {sorted(widths)}")
    bad = set("".join(lines)) - set("#.")
    if bad:
        raise ValueError(f"map file {path}: unexpected characters {sorted(bad)} (use '#' and '.')")
    return np.array([[c == "#" for c in ln] for ln in lines], dtype=bool)[::-1].copy()


def save_map_png(grid: torch.Tensor, path: str | os.PathLike) -> None:
    """Save a map as a black-and-white PNG (obstacles black), top row first (see module docstring)."""
    import matplotlib.image as mpimg

    grid = validate_map(grid)
    img = np.where(grid.cpu().numpy()[::-1], 0, 255).astype(np.uint8)
    mpimg.imsave(path, np.stack([img] * 3, -1))


def builtin_map(name: str) -> torch.Tensor:
    """One of the shipped 400 x 600 maps: ``"sparse"`` or ``"clustered"`` (Fig. 7 analogues)."""
    if name not in BUILTIN_MAPS:
        raise ValueError(f"unknown built-in map {name!r}; choose one of {BUILTIN_MAPS}")
    return load_map(MAP_DIR / f"{name}.png")


def resolve_map(spec) -> torch.Tensor:
    """A built-in name, a file path, or a tensor/array -> validated bool map ``[H, W]``."""
    if isinstance(spec, str) and spec in BUILTIN_MAPS:
        return builtin_map(spec)
    if isinstance(spec, (str, os.PathLike)):
        return load_map(spec)
    return validate_map(spec)


def generate_map(
    kind: str = "sparse",
    height: int = 400,
    width: int = 600,
    seed: int = 0,
    num_obstacles: int | None = None,
    border: bool = True,
) -> torch.Tensor:
    """A seeded random map of axis-aligned rectangular obstacles, bool ``[height, width]``.

    ``"sparse"``: ``num_obstacles`` (default 40) rectangles with sides 8-30 cells placed uniformly
    (Fig. 7(a)). ``"clustered"``: ``num_obstacles`` (default 6) clusters, each of 14 rectangles with
    sides 6-24 cells scattered (normal, sd 18 cells) around a centre, one centre per vertical
    strip of the map (Fig. 7(b)). Sizes
    scale with ``min(height, width) / 400``. With ``border`` the outermost cells are walls. The same
    arguments give the same map (a CPU ``torch.Generator`` seeded with ``seed``).
    """
    if kind not in BUILTIN_MAPS:
        raise ValueError(f"kind must be one of {BUILTIN_MAPS}, got {kind!r}")
    if int(height) < MIN_SIDE or int(width) < MIN_SIDE:
        raise ValueError(f"height and width must be >= {MIN_SIDE}, got {height} x {width}")
    if num_obstacles is not None and int(num_obstacles) < 0:
        raise ValueError(f"num_obstacles must be >= 0, got {num_obstacles}")
    g = torch.Generator().manual_seed(int(seed))
    scale = min(height, width) / 400.0
    grid = torch.zeros(height, width, dtype=torch.bool)

    def rand(n, lo, hi):
        return lo + (hi - lo) * torch.rand(n, generator=g, dtype=torch.float64)

    if kind == "sparse":
        n = 40 if num_obstacles is None else int(num_obstacles)
        cx, cy = rand(n, 0, width), rand(n, 0, height)
        sx, sy = rand(n, 8 * scale, 30 * scale), rand(n, 8 * scale, 30 * scale)
    else:
        k = 6 if num_obstacles is None else int(num_obstacles)
        per = 14
        # one cluster per vertical strip of the map, so clusters do not pile up on each other
        ccx = (torch.arange(k, dtype=torch.float64) + rand(k, 0.25, 0.75)) * (width / max(k, 1))
        ccy = rand(k, 0.15 * height, 0.85 * height)
        cx = (ccx.repeat_interleave(per) + 18 * scale * torch.randn(k * per, generator=g, dtype=torch.float64))
        cy = (ccy.repeat_interleave(per) + 18 * scale * torch.randn(k * per, generator=g, dtype=torch.float64))
        sx, sy = rand(k * per, 6 * scale, 24 * scale), rand(k * per, 6 * scale, 24 * scale)
    ys = torch.arange(height, dtype=torch.float64)[:, None]
    xs = torch.arange(width, dtype=torch.float64)[None, :]
    for i in range(cx.numel()):  # map generation only, never in a step
        grid |= ((xs - cx[i]).abs() <= sx[i] / 2) & ((ys - cy[i]).abs() <= sy[i] / 2)
    if border:
        grid[0, :] = grid[-1, :] = True
        grid[:, 0] = grid[:, -1] = True
    return grid


def inflate(grid: torch.Tensor, radius: float) -> torch.Tensor:
    """Configuration space of a disc robot: cells whose centre lies within ``radius`` cells of an
    obstacle cell centre, bool ``[..., H, W]``. ``radius = 0`` returns the map itself. Cells
    outside the map count as obstacles (the border is a wall).
    """
    if radius < 0:
        raise ValueError(f"radius must be >= 0, got {radius}")
    r = int(np.floor(radius))
    if r == 0:
        return grid.clone()
    pad = torch.nn.functional.pad(grid.to(torch.float32), (r, r, r, r), value=1.0)
    d = torch.arange(-r, r + 1, dtype=torch.float32)
    kernel = ((d[:, None] ** 2 + d[None, :] ** 2) <= radius**2 + 1e-9).to(torch.float32)
    lead = grid.shape[:-2]
    x = pad.reshape(-1, 1, *pad.shape[-2:])
    out = torch.nn.functional.conv2d(x, kernel[None, None]) > 0.5
    return out.reshape(*lead, *grid.shape[-2:])
