"""Pictures of demonstrations for a person: a PNG mosaic of one episode, or an MP4/GIF video."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from patchail.demos.format import Demos, DemoFormatError
from patchail.io import atomic_write_bytes


def check_episode(demos: Demos, episode: int) -> None:
    if not 0 <= episode < demos.num_episodes:
        raise DemoFormatError(f"{demos.path}: episode {episode} out of range: the file has {demos.num_episodes}")


def episode_frames(demos: Demos, episode: int, image_size: int, every: int = 2,
                   picks: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(frames (T, H, W, 3) uint8, rewards-so-far (T,))`` of one episode, one frame per ``every`` steps,
    or only the observations at positions ``picks`` of the episode (a state file renders just those)."""
    check_episode(demos, episode)
    step_sl = demos.episode_slices()[episode]
    obs_sl = demos.episode_slices(1)[episode]
    rewards = demos.rewards[step_sl] if demos.rewards is not None else np.zeros(step_sl.stop - step_sl.start)
    cum = np.concatenate([[0.0], np.cumsum(rewards)])
    if demos.kind == "states":
        from patchail.envs import make_env

        env = make_env(demos.task, image_size=image_size, camera=demos.meta.get("camera"))
        idx = np.arange(0, obs_sl.stop - obs_sl.start, every) if picks is None else np.asarray(picks)
        frames = np.stack([env.render_state(demos.states[obs_sl.start + t]) for t in idx])
        env.close()
    else:
        idx = np.arange(0, obs_sl.stop - obs_sl.start) if picks is None else np.asarray(picks)
        frames = demos.frames[obs_sl][idx]
    ratio = len(cum) / (obs_sl.stop - obs_sl.start)
    return frames.transpose(0, 2, 3, 1), cum[np.minimum((idx * ratio).astype(int), len(cum) - 1)]


def mosaic(frames: np.ndarray, labels: list[str], columns: int = 6):
    """A PIL image: ``frames`` ``(N, H, W, 3)`` in a grid with a caption under each."""
    from PIL import Image, ImageDraw

    n, h, w, _ = frames.shape
    rows = (n + columns - 1) // columns
    cap = 14
    canvas = Image.new("RGB", (columns * (w + 4) + 4, rows * (h + cap + 4) + 4), "white")
    draw = ImageDraw.Draw(canvas)
    for i, (frame, label) in enumerate(zip(frames, labels)):
        x, y = 4 + (i % columns) * (w + 4), 4 + (i // columns) * (h + cap + 4)
        canvas.paste(Image.fromarray(frame), (x, y))
        draw.text((x, y + h + 1), label, fill="black")
    return canvas


def write_view(demos: Demos, out: str | Path, episode: int = 0, image_size: int = 84) -> Path:
    """Write a mosaic (``.png``) or a video (``.mp4``, ``.gif``) of ``episode``, atomically."""
    out = Path(out)
    suffix = out.suffix.lower()
    if suffix not in (".png", ".mp4", ".gif"):
        raise DemoFormatError(f"{out}: --out must end in .png, .mp4 or .gif")
    if suffix == ".png":
        check_episode(demos, episode)
        n_obs = int(demos.episode_steps[episode]) + 1
        pick = np.linspace(0, n_obs - 1, 12).astype(int)  # 12 of the episode's observations, rendered alone
        frames, cum = episode_frames(demos, episode, image_size, picks=pick)
        labels = [f"t={t} R={c:.0f}" for t, c in zip(pick, cum)]
        image = mosaic(frames, labels)

        def write(fh) -> None:
            image.save(fh, format="PNG")
    else:
        import imageio.v3 as iio

        frames, _ = episode_frames(demos, episode, image_size, every=2 if demos.kind == "states" else 1)

        def write(fh) -> None:
            buf = io.BytesIO()
            if suffix == ".gif":
                iio.imwrite(buf, frames, extension=".gif", duration=40, loop=0)
            else:
                iio.imwrite(buf, frames, extension=".mp4", fps=25, codec="libx264", macro_block_size=4)
            fh.write(buf.getvalue())
    atomic_write_bytes(out, write)
    return out
