"""Regenerate docs/response.png (the README's picture): python docs/make_response.py"""

from pathlib import Path

from twsbr_gym.controllers import make_controller
from twsbr_gym.rollout import make_rollout_env, rollout
from twsbr_gym.tuners.figures.plots import response_figure

CURVES = [
    ("LQR", "lqr", None),
    ("SFSMC (default: robust-tuned)", "sfsmc", None),
    ("SMC decoupled (default)", "smc", None),
    ("SFSMC, the paper's gains", "sfsmc", "paper-mpso"),
]

if __name__ == "__main__":
    curves = []
    for label, controller, preset in CURVES:
        tr = rollout(make_controller(controller, preset), make_rollout_env(1), options={"state": [0, 0, 0.1, 0]})
        curves.append((label, tr, 0))
    response_figure(curves, Path(__file__).with_name("response.png"), title="1 m step at t = 1 s from theta0 = 0.1 rad, 24 V")
