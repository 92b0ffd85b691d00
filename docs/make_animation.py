"""Regenerate docs/robot-push.gif (the README's and the env page's picture): python docs/make_animation.py

The SFSMC ``default`` preset on ``gym.make("TWSBR-v0", scenario="push", render_mode="rgb_array")``
from theta0 = 0.1 rad: the +1 m step at t = 1 s, then the scenario's 20 N push at the top for
0.1 s at t = 5 s (the red arrow, shown ten times slower). Needs the ``render`` extra (pygame); Pillow comes with matplotlib.
"""

from pathlib import Path

import gymnasium as gym
import numpy as np
from PIL import Image, ImageDraw

import twsbr_gym  # noqa: F401  (registers TWSBR-v0)
from twsbr_gym.controllers import make_controller

SECONDS = 7.0
EVERY = 4  # one frame in four control periods: 25 frames per second of simulated time
SIZE = (300, 200)  # half the renderer's 600 x 400 pixels


def frames(policy, seconds: float = SECONDS, every: int = EVERY) -> list[tuple[np.ndarray, str]]:
    """Every ``every``-th frame of the episode with its caption (the time, the reference, the push)."""
    env = gym.make("TWSBR-v0", scenario="push", render_mode="rgb_array")
    obs, _ = env.reset(seed=0, options={"state": [0.0, 0.0, 0.1, 0.0]})
    shots = [(env.render(), "t = 0.0 s")]
    for k in range(1, int(round(seconds / 0.01)) + 1):
        obs, _, terminated, truncated, info = env.step(np.asarray(policy.act(obs[None]), dtype=np.float32)[0])
        if k % every == 0:
            caption = f"t = {info['t']:.1f} s   x_ref = {obs[4]:.0f} m"
            if abs(info["force"]) > 0:
                caption += f"   push {info['force']:.0f} N"
            shots.append((env.render(), caption))
        if terminated or truncated:
            break
    env.close()
    return shots


def save_gif(shots: list[tuple[np.ndarray, str]], path: Path, every: int = EVERY) -> None:
    images = []
    for shot, caption in shots:
        image = Image.fromarray(shot).resize(SIZE, Image.LANCZOS)
        ImageDraw.Draw(image).text((8, 6), caption, fill=(0, 0, 0))
        images.append(image.convert("P", palette=Image.ADAPTIVE, colors=32))
    slow = 10  # the push lasts 0.1 s: shown ten times slower, so that the eye catches it
    durations = [every * 10 * (slow if "push" in caption else 1) for _, caption in shots]
    images[0].save(path, save_all=True, append_images=images[1:], duration=durations, loop=0, optimize=True)


if __name__ == "__main__":
    save_gif(frames(make_controller("sfsmc", "default")), Path(__file__).with_name("robot-push.gif"))
