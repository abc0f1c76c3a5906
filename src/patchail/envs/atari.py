"""Atari games as pixel environments, with the data protocol of the paper's Atari demos.

The paper's Atari demonstrations come from RL Unplugged (Dopamine DQN replay), so the protocol is
Dopamine's: sticky actions with probability 0.25 and no no-op starts; 4 emulator frames per agent
step, the observation the pixel-wise maximum of the last two; 84 x 84 grayscale; a stack of 4
frames, the first repeated at reset; no terminal on a lost life; episodes capped at 20 000 agent
steps (the authors' runs).

The emulator runs with ALE's own stickiness off: the previous action is repeated, per emulator
frame, from this environment's seeded generator, which is part of :meth:`get_rng_state`. ALE's
stickiness is not part of its cloned state, so only this way does a seed plus the agent's actions
replay an episode exactly. Frames are resized by area averaging (Pillow's box filter), so no
OpenCV is needed.
"""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np
from gymnasium import spaces

from patchail.errors import UnknownTaskError
from patchail.tasks import PAPER_ATARI_GAMES

#: The paper's four games (its appendix), by task name.
ATARI_GAMES: dict[str, str] = {task: task for task in PAPER_ATARI_GAMES}
#: Other ale-py games are ``atari/<Game>`` (e.g. ``atari/Breakout``).
ATARI_PREFIX = "atari/"


def atari_rom(task: str) -> str:
    """The ale-py ROM id of an Atari task (``freeway`` or ``atari/Freeway``); an error otherwise."""
    from ale_py import roms

    game = ATARI_GAMES.get(task)
    if game is None and task.startswith(ATARI_PREFIX):
        game = task[len(ATARI_PREFIX):]
    available = {name.lower(): name for name in roms.get_all_rom_ids()}
    if game is None or game.lower().replace("_", "") not in {k.replace("_", "") for k in available}:
        raise UnknownTaskError(f"unknown Atari task {task!r}; the paper's games are {', '.join(ATARI_GAMES)}, "
                               f"and any ale-py game is atari/<Game>")
    return next(v for k, v in available.items() if k.replace("_", "") == game.lower().replace("_", ""))


def atari_num_actions(task: str) -> int:
    """Size of an Atari game's minimal action set (the learner's ``Discrete(n)``)."""
    from ale_py import ALEInterface, LoggerMode, roms

    ALEInterface.setLoggerMode(LoggerMode.Error)
    ale = ALEInterface()
    ale.loadROM(roms.get_rom_path(atari_rom(task)))
    return len(ale.getMinimalActionSet())


class AtariEnv:
    """An Atari game through ALE: observations ``(frame_stack, S, S)`` uint8 grayscale, actions
    ``Discrete(n)`` over the game's minimal action set, rewards summed over an agent step.

    ``info["frames"]`` counts the emulator frames of the step (``frame_skip``, fewer at game
    over): the unit of ``--frames`` for Atari.
    """

    def __init__(self, task: str, seed: int = 0, frame_skip: int = 4, frame_stack: int = 4, image_size: int = 84,
                 sticky: float = 0.25, max_episode_steps: int = 20_000) -> None:
        from ale_py import ALEInterface, LoggerMode, roms

        ALEInterface.setLoggerMode(LoggerMode.Error)
        self.task, self.rom = task, atari_rom(task)
        self._rom_path = roms.get_rom_path(self.rom)
        self.frame_skip, self.frame_stack, self.image_size = frame_skip, frame_stack, image_size
        self.sticky, self.max_episode_steps = sticky, max_episode_steps
        self.ale = ALEInterface()
        self.ale.setFloat("repeat_action_probability", 0.0)  # stickiness is drawn here (module doc)
        self.ale.setInt("frame_skip", 1)
        self.ale.setInt("random_seed", int(seed) % 2**31)
        self.ale.loadROM(self._rom_path)
        self.actions = list(self.ale.getMinimalActionSet())
        self.rng = np.random.default_rng(seed)
        self.action_space = spaces.Discrete(len(self.actions), seed=seed)
        self.observation_space = spaces.Box(0, 255, shape=(frame_stack, image_size, image_size), dtype=np.uint8)
        self._frames: deque[np.ndarray] = deque(maxlen=frame_stack)
        self._previous = 0  # index of the last action the emulator executed
        self._steps = 0

    # ------------------------------------------------------------------ frames
    def _screen(self) -> np.ndarray:
        return self.ale.getScreenGrayscale()

    def _resize(self, screen: np.ndarray) -> np.ndarray:
        from PIL import Image

        size = (self.image_size, self.image_size)
        return np.asarray(Image.fromarray(screen).resize(size, Image.Resampling.BOX), dtype=np.uint8)

    def _observation(self) -> np.ndarray:
        return np.stack(list(self._frames), axis=0)

    # ------------------------------------------------------------------ episodes
    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:  # a fresh stream (evaluation episodes seed each one)
            self.rng = np.random.default_rng(seed)
            # the emulator's own generator too: reset_game() alone carries its state over from the
            # episodes played before, so the same seed would start a different game
            self.ale.setInt("random_seed", int(seed) % 2**31)
            self.ale.loadROM(self._rom_path)
        self.ale.reset_game()
        self._previous, self._steps = 0, 0
        frame = self._resize(self._screen())
        self._frames.clear()
        self._frames.extend([frame] * self.frame_stack)
        return self._observation(), {}

    def step(self, action):
        action = int(action)
        if not 0 <= action < len(self.actions):
            raise ValueError(f"action must be in 0..{len(self.actions) - 1}, got {action}")
        reward, frames, last_two = 0.0, 0, []
        for i in range(self.frame_skip):
            if self.rng.random() >= self.sticky:  # with probability `sticky` the emulator repeats
                self._previous = action
            reward += self.ale.act(self.actions[self._previous])
            frames += 1
            if i >= self.frame_skip - 2:
                last_two.append(self._screen())
            if self.ale.game_over():
                break
        screen = np.maximum(*last_two) if len(last_two) == 2 else (last_two[0] if last_two else self._screen())
        self._frames.append(self._resize(screen))
        self._steps += 1
        terminated = self.ale.game_over()
        truncated = not terminated and self._steps >= self.max_episode_steps
        return self._observation(), float(reward), terminated, truncated, {"frames": frames}

    # ------------------------------------------------------------------ state
    def get_rng_state(self) -> dict[str, Any]:
        return {"rng": self.rng.bit_generator.state, "previous": self._previous}

    def set_rng_state(self, state: dict[str, Any]) -> None:
        self.rng.bit_generator.state = state["rng"]
        self._previous = int(state["previous"])

    def clone_state(self):
        """The emulator and stickiness state, for lookahead planners (:meth:`restore_state`)."""
        return self.ale.cloneState(), self.rng.bit_generator.state, self._previous, self._steps, list(self._frames)

    def restore_state(self, state) -> None:
        ale_state, rng, previous, steps, frames = state
        self.ale.restoreState(ale_state)
        self.rng.bit_generator.state = rng
        self._previous, self._steps = previous, steps
        self._frames.clear()
        self._frames.extend(frames)

    def close(self) -> None:
        self.ale = None
