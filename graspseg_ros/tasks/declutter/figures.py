"""The pictures of a declutter run: per-attempt images, the contact sheet (a row of images per attempt) and the plots
(success over attempts, stage times, the benchmark's GSR / DR), all from the records."""
from __future__ import annotations

import math
import re
import warnings
from pathlib import Path
from typing import Any, Mapping, Sequence

import cv2
import numpy as np

from graspseg_ros.tasks.declutter.records import AttemptRecord, stage_names
from graspseg_ros.tasks.declutter.tables import fmt, num

ATTEMPT_IMAGE_DIR = "attempts"
_KEY_PATTERN = re.compile(r"^[A-Za-z0-9_\-]+$")

def _rgb_to_bgr(image: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(image[..., ::-1])


def _as_rgb(key: str, image: np.ndarray) -> np.ndarray:
    """An image to save as RGB uint8: (H, W, 3) uint8 as is, (H, W) float depth (m) colourised, (H, W) integer
    instance labels colourised, (H, W) bool masks as black / white."""
    from graspseg_ros.visualization import colourise_depth, colourise_labels

    arr = np.asarray(image)
    if arr.ndim == 3 and arr.shape[2] == 3 and arr.dtype == np.uint8:
        return arr
    if arr.ndim == 2 and arr.size:
        if arr.dtype == np.bool_:
            return np.repeat((arr.astype(np.uint8) * 255)[..., None], 3, axis=2)
        if np.issubdtype(arr.dtype, np.floating):
            return colourise_depth(arr.astype(np.float32))
        if np.issubdtype(arr.dtype, np.integer):
            if arr.min() < 0:
                raise ValueError(f"image {key!r}: label images must be >= 0, got min {arr.min()}")
            return colourise_labels(arr.astype(np.int64))
    raise ValueError(f"image {key!r}: expected RGB uint8 (H, W, 3), float depth (H, W), integer labels (H, W) or a "
                     f"bool mask (H, W); got {arr.dtype} {arr.shape}")


def attempt_image_name(episode: int, attempt: int, key: str) -> str:
    """Relative path (posix) of an attempt image: attempts/ep{E:02d}_att{A:02d}_{key}.png."""
    if not _KEY_PATTERN.match(key):
        raise ValueError(f"image key {key!r} must be letters, digits, '_' or '-' (it becomes part of a file name)")
    return f"{ATTEMPT_IMAGE_DIR}/ep{int(episode):02d}_att{int(attempt):02d}_{key}.png"


def save_attempt_images(folder: str | Path, episode: int, attempt: int,
                        images: Mapping[str, np.ndarray]) -> dict[str, str]:
    """Writes the images of one attempt as PNG under folder/attempts/ and returns {key: path relative to folder}
    in the order given. RGB uint8 (H, W, 3) images are written as they are (converted to BGR for OpenCV); float
    depth (H, W, m, NaN invalid) is colourised first (:func:`graspseg_ros.visualization.colourise_depth`), integer
    (H, W) images are treated as instance labels and bool (H, W) as masks. ValueError for other images or keys that
    are not file-name safe; OSError when a file cannot be written."""
    root = Path(folder)
    (root / ATTEMPT_IMAGE_DIR).mkdir(parents=True, exist_ok=True)
    out: dict[str, str] = {}
    for key, image in images.items():
        rel = attempt_image_name(episode, attempt, key)
        rgb = _as_rgb(key, image)
        if not cv2.imwrite(str(root / rel), _rgb_to_bgr(rgb)):
            raise OSError(f"could not write {root / rel}")
        out[key] = rel
    return out


# ------------------------------------------------------------------------------------------------ contact sheet
_SHEET_BG = (32, 32, 32)
_CAPTION_H = 24
_GAP = 4
_MIN_SHEET_W = 360
_FONT = cv2.FONT_HERSHEY_SIMPLEX


def _ascii(text: str) -> str:
    """Hershey fonts draw ASCII only."""
    return text.encode("ascii", "replace").decode("ascii")


def attempt_caption(att: AttemptRecord) -> str:
    """'ep E #A: object, q=0.87, success' (or the failure reason instead of 'success')."""
    name = att.object_name or (f"id {att.instance_id}" if att.instance_id >= 0 else "?")
    return f"ep {att.episode} #{att.attempt}: {name}, q={fmt(att.grasp_quality)}, {att.outcome}"


def _read_rgb(path: Path) -> np.ndarray | None:
    if not path.is_file():
        return None
    try:
        bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    except (cv2.error, OSError):
        bgr = None
    if bgr is None or bgr.size == 0:
        return None
    return bgr[..., ::-1]


def _tile(image: np.ndarray, key: str, height: int) -> np.ndarray:
    h, w = image.shape[:2]
    width = max(1, int(round(w * height / h)))
    tile = np.ascontiguousarray(cv2.resize(image, (width, height), interpolation=cv2.INTER_AREA))
    cv2.putText(tile, _ascii(key), (3, height - 5), _FONT, 0.4, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(tile, _ascii(key), (3, height - 5), _FONT, 0.4, (255, 255, 255), 1, cv2.LINE_AA)
    return tile


def _attempt_row(folder: Path, att: AttemptRecord, height: int) -> tuple[str, list[np.ndarray]]:
    tiles = []
    for key, rel in att.images.items():
        image = _read_rgb(folder / rel)
        if image is None:
            warnings.warn(f"contact sheet: skipping missing or unreadable image {folder / rel} "
                          f"(episode {att.episode}, attempt {att.attempt}, key {key!r})", RuntimeWarning, stacklevel=3)
            continue
        tiles.append(_tile(image, key, height))
    caption = attempt_caption(att) + ("" if tiles else " (no images)")
    return caption, tiles


def build_contact_sheet(folder: str | Path, attempts: Sequence[AttemptRecord], row_height: int = 160,
                        max_rows: int = 150) -> np.ndarray | None:
    """RGB uint8 contact sheet of the attempts' images (paths relative to ``folder``): one row per attempt with a
    caption (:func:`attempt_caption`, green for success, red for failure) above its images in the order of the
    ``images`` keys, each scaled to ``row_height`` px. Missing / unreadable images are skipped with a
    RuntimeWarning. Only the first ``max_rows`` attempts are shown (a warning says so). None without attempts."""
    if row_height < 8 or max_rows < 1:
        raise ValueError(f"need row_height >= 8 px and max_rows >= 1, got {row_height}, {max_rows}")
    if not attempts:
        return None
    if len(attempts) > max_rows:
        warnings.warn(f"contact sheet: showing the first {max_rows} of {len(attempts)} attempts", RuntimeWarning,
                      stacklevel=2)
    root = Path(folder)
    rows = [(att, *_attempt_row(root, att, row_height)) for att in attempts[:max_rows]]
    widths = [sum(t.shape[1] for t in tiles) + _GAP * (len(tiles) + 1) for _, _, tiles in rows]
    text_widths = [cv2.getTextSize(_ascii(c), _FONT, 0.5, 1)[0][0] + 2 * _GAP for _, c, _ in rows]
    sheet_w = max([_MIN_SHEET_W] + widths + text_widths)
    heights = [_CAPTION_H + (row_height + _GAP if tiles else 0) for _, _, tiles in rows]
    sheet = np.full((sum(heights) + _GAP, sheet_w, 3), _SHEET_BG, np.uint8)
    y = _GAP
    for (att, caption, tiles), h in zip(rows, heights):
        colour = (120, 230, 120) if att.success else (255, 110, 110)
        cv2.putText(sheet, _ascii(caption), (_GAP, y + _CAPTION_H - 8), _FONT, 0.5, colour, 1, cv2.LINE_AA)
        x = _GAP
        for tile in tiles:
            sheet[y + _CAPTION_H:y + _CAPTION_H + row_height, x:x + tile.shape[1]] = tile
            x += tile.shape[1] + _GAP
        y += h
    return sheet


def _placeholder(text: str, size: tuple[int, int] = (80, _MIN_SHEET_W)) -> np.ndarray:
    img = np.full(size + (3,), _SHEET_BG, np.uint8)
    cv2.putText(img, _ascii(text), (10, size[0] // 2 + 5), _FONT, 0.5, (220, 220, 220), 1, cv2.LINE_AA)
    return img


def write_contact_sheet(path: str | Path, folder: str | Path, attempts: Sequence[AttemptRecord],
                        row_height: int = 160, max_rows: int = 150) -> None:
    """Writes :func:`build_contact_sheet` as a PNG (a placeholder image when there are no attempts)."""
    sheet = build_contact_sheet(folder, attempts, row_height, max_rows)
    if sheet is None:
        sheet = _placeholder("no attempts")
    if not cv2.imwrite(str(path), _rgb_to_bgr(sheet)):
        raise OSError(f"could not write {path}")


def contact_sheet_page_name(page: int, first: str = "contact_sheet.png") -> str:
    """The file of page ``page`` (0-based) of the contact sheets: ``first``, then ``contact_sheet_p02.png``, ..."""
    stem, dot, ext = first.rpartition(".")
    return first if page == 0 else f"{stem}_p{page + 1:02d}{dot}{ext}"


def write_contact_sheets(folder: str | Path, attempts: Sequence[AttemptRecord], first: str = "contact_sheet.png",
                         page_rows: int = 25, row_height: int = 160) -> list[Path]:
    """The contact sheet in pages of ``page_rows`` attempts (`contact_sheet_page_name`), in ``folder``. Attempts are
    only ever appended, so a full page that is already on disk is left as it is: each call builds at most the pages
    that changed, and the memory it takes does not grow with the run. The paths of every page."""
    root = Path(folder)
    pages = max(1, -(-len(attempts) // page_rows))
    paths = [root / contact_sheet_page_name(k, first) for k in range(pages)]
    for k, path in enumerate(paths):
        if k < pages - 1 and path.is_file():
            continue
        write_contact_sheet(path, root, attempts[k * page_rows:(k + 1) * page_rows], row_height, page_rows)
    return paths


def _figure(width_in: float, height_in: float) -> Any:
    """A matplotlib Figure drawn by the Agg canvas (no pyplot, no global backend state)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, height_in), dpi=100)
    FigureCanvasAgg(fig)
    return fig


def plot_success_per_attempt(path: str | Path, attempts: Sequence[AttemptRecord], title: str = "") -> None:
    """Cumulative GSR (%) over the attempts in run order, a green dot per success and a red cross per failure,
    dotted lines where a new episode starts."""
    fig = _figure(max(6.0, min(16.0, 0.15 * len(attempts) + 4.0)), 3.6)
    ax = fig.add_subplot(1, 1, 1)
    if attempts:
        x = np.arange(1, len(attempts) + 1)
        ok = np.array([a.success for a in attempts])
        cum = 100.0 * np.cumsum(ok) / x
        ax.plot(x, cum, color="tab:blue", lw=1.5, label="cumulative GSR")
        ax.scatter(x[ok], cum[ok], color="tab:green", marker="o", zorder=3, label="success")
        ax.scatter(x[~ok], cum[~ok], color="tab:red", marker="x", zorder=3, label="failure")
        for i in range(1, len(attempts)):
            if attempts[i].episode != attempts[i - 1].episode:
                ax.axvline(i + 0.5, color="grey", ls=":", lw=1)
        ax.set_xlim(0.5, len(attempts) + 0.5)
        ax.legend(loc="lower right", fontsize=8)
    else:
        ax.text(0.5, 0.5, "no attempts", ha="center", va="center", transform=ax.transAxes)
    ax.set_ylim(-2, 102)
    ax.set_xlabel("attempt (run order)")
    ax.set_ylabel("cumulative GSR %")
    ax.set_title(title or "grasp success over attempts")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(str(path))


def plot_stage_times(path: str | Path, attempts: Sequence[AttemptRecord], title: str = "") -> None:
    """Stacked bars of the stage times (s) per attempt; 'other' (grey) is the rest of the attempt's wall time."""
    fig = _figure(max(7.0, min(17.0, 0.25 * len(attempts) + 5.0)), 3.8)
    ax = fig.add_subplot(1, 1, 1)
    stages = stage_names(attempts)
    if attempts:
        x = np.arange(len(attempts))
        bottom = np.zeros(len(attempts))
        cmap = ("tab:blue", "tab:orange", "tab:green", "tab:purple", "tab:brown", "tab:pink", "tab:olive",
                "tab:cyan", "tab:red")
        for k, stage in enumerate(stages):
            vals = np.nan_to_num(np.array([a.stage_times_s.get(stage, 0.0) for a in attempts], float), nan=0.0)
            ax.bar(x, vals, bottom=bottom, color=cmap[k % len(cmap)], label=stage)
            bottom += vals
        walls = np.array([a.wall_time_s for a in attempts], float)
        other = np.where(np.isfinite(walls), np.maximum(walls - bottom, 0.0), 0.0)
        if np.any(other > 0):
            ax.bar(x, other, bottom=bottom, color="lightgrey", label="other")
        if len(attempts) <= 40:
            ax.set_xticks(x)
            ax.set_xticklabels([f"{a.episode}.{a.attempt}" for a in attempts], rotation=90, fontsize=7)
        if stages or np.any(other > 0):
            ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    else:
        ax.text(0.5, 0.5, "no attempts", ha="center", va="center", transform=ax.transAxes)
    ax.set_xlabel("attempt (episode.attempt)")
    ax.set_ylabel("wall time s")
    ax.set_title(title or "stage times per attempt")
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(str(path))


def plot_benchmark(path: str | Path, rows: Sequence[Mapping[str, Any]]) -> None:
    """Grouped bars of GSR % and DR % per benchmark row (NaN drawn as a missing bar)."""
    fig = _figure(max(6.0, min(18.0, 1.2 * len(rows) + 3.0)), 4.0)
    ax = fig.add_subplot(1, 1, 1)
    if rows:
        x = np.arange(len(rows))
        gsr = np.array([100.0 * num((r.get("metrics") or {}).get("gsr")) for r in rows])
        dr = np.array([100.0 * num((r.get("metrics") or {}).get("dr")) for r in rows])
        for offset, vals, name, colour in ((-0.2, gsr, "GSR %", "tab:blue"), (0.2, dr, "DR %", "tab:orange")):
            heights = np.nan_to_num(vals, nan=0.0)
            bars = ax.bar(x + offset, heights, width=0.4, label=name, color=colour)
            for bar, v in zip(bars, vals):
                ax.text(bar.get_x() + bar.get_width() / 2, bar.get_height() + 1,
                        f"{v:.0f}" if math.isfinite(v) else "n/a", ha="center", va="bottom", fontsize=7)
        ax.set_xticks(x)
        ax.set_xticklabels([str(r.get("label", "")) for r in rows], rotation=30, ha="right", fontsize=8)
        ax.legend(fontsize=8)
    else:
        ax.text(0.5, 0.5, "no rows", ha="center", va="center", transform=ax.transAxes)
    ax.set_ylim(0, 110)
    ax.set_ylabel("%")
    ax.set_title("declutter benchmark: GSR and DR")
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(str(path))
