"""Frames of the robot: wheel, body, payload, force arrow and the reference marker (pygame)."""

from __future__ import annotations

import math

import numpy as np

from twsbr_gym.params import PlantParams

__all__ = ["Renderer"]

WIDTH, HEIGHT = 600, 400
SCALE = 300.0  # pixels per metre


class Renderer:
    """Draws one frame with pygame; ``mode`` is ``"rgb_array"`` (returns HxWx3 uint8) or ``"human"``."""

    def __init__(self, mode: str, fps: int):
        try:
            import pygame
            from pygame import gfxdraw
        except ImportError as exc:
            from gymnasium.error import DependencyNotInstalled

            raise DependencyNotInstalled(
                "rendering needs the render extra: pip install -c constraints.txt -e '.[render]'"
            ) from exc
        self.pygame, self.gfxdraw = pygame, gfxdraw
        self.mode, self.fps = mode, fps
        if mode == "human":
            pygame.display.init()
            self.screen = pygame.display.set_mode((WIDTH, HEIGHT))
        else:
            self.screen = pygame.Surface((WIDTH, HEIGHT))
        self.clock = pygame.time.Clock()

    def draw(
        self,
        state: tuple[float, float, float, float],
        x_ref: float,
        params: PlantParams,
        payload_mass: float,
        payload_position: float,
        force: float,
    ) -> np.ndarray | None:
        pg, gfx = self.pygame, self.gfxdraw
        x, _, theta, _ = state
        surf = pg.Surface((WIDTH, HEIGHT))
        surf.fill((255, 255, 255))
        # the camera follows the robot so that it stays in view; ground at y = 60 px
        centre = x
        ground = 60

        def px(xm: float, ym: float) -> tuple[int, int]:
            return int(WIDTH / 2 + (xm - centre) * SCALE), int(ground + ym * SCALE)

        gfx.hline(surf, 0, WIDTH, ground, (0, 0, 0))
        for tick in range(math.floor(centre - 1.2), math.ceil(centre + 1.2) + 1):
            tx, _ = px(tick, 0)
            gfx.vline(surf, tx, ground - 6, ground, (0, 0, 0))
        rx, _ = px(x_ref, 0)
        gfx.filled_trigon(surf, rx, ground, rx - 7, ground - 14, rx + 7, ground - 14, (30, 160, 60))
        r = params.wheel_radius
        wx, wy = px(x, r)
        top_len = 2.0 * params.com_height
        bx, by = px(x + top_len * math.sin(theta), r + top_len * math.cos(theta))
        body_w = 8
        dx, dy = math.cos(theta) * body_w, -math.sin(theta) * body_w
        poly = [(wx - dx, wy - dy), (wx + dx, wy + dy), (bx + dx, by + dy), (bx - dx, by - dy)]
        gfx.filled_polygon(surf, poly, (202, 152, 101))
        gfx.aapolygon(surf, poly, (120, 80, 40))
        gfx.filled_circle(surf, wx, wy, int(r * SCALE), (60, 60, 60))
        gfx.aacircle(surf, wx, wy, int(r * SCALE), (0, 0, 0))
        if payload_mass > 0:
            q = payload_position * params.com_height
            qx, qy = px(x + q * math.sin(theta), r + q * math.cos(theta))
            size = int(6 + 4 * payload_mass)
            gfx.filled_circle(surf, qx, qy, size, (70, 110, 200))
        if abs(force) > 1e-9:
            length = int(max(20.0, min(120.0, 4.0 * abs(force))))
            sign = 1 if force > 0 else -1
            ax, ay = bx - sign * length, by
            pg.draw.line(surf, (220, 30, 30), (ax, ay), (bx, by), 3)
            gfx.filled_trigon(surf, bx, by, bx - sign * 10, by - 6, bx - sign * 10, by + 6, (220, 30, 30))
        surf = pg.transform.flip(surf, False, True)
        self.screen.blit(surf, (0, 0))
        if self.mode == "human":
            pg.event.pump()
            self.clock.tick(self.fps)
            pg.display.flip()
            return None
        return np.transpose(np.array(pg.surfarray.pixels3d(self.screen)), axes=(1, 0, 2)).copy()

    def close(self) -> None:
        if self.mode == "human":
            self.pygame.display.quit()
        self.pygame.quit()
