"""A slow, obviously-correct replay used only to check :class:`patchail.data.ReplayBuffer`.

It keeps every step forever as plain Python lists and answers questions by walking them.
"""

from __future__ import annotations

import numpy as np


class ReferenceReplay:
    def __init__(self, capacity, frame_stack, nstep, gamma):
        self.capacity, self.k, self.n, self.gamma = capacity, frame_stack, nstep, gamma
        self.steps = []  # dicts: episode, pos, frame, action, reward, terminal

    def add_first(self, frame):
        ep = (self.steps[-1]["episode"] + 1) if self.steps else 0
        self.steps.append(dict(episode=ep, pos=0, frame=frame, action=None, reward=0.0, terminal=False))

    def add(self, action, reward, frame, terminal):
        last = self.steps[-1]
        self.steps.append(dict(episode=last["episode"], pos=last["pos"] + 1, frame=frame,
                               action=np.asarray(action, np.float32), reward=float(reward), terminal=terminal))

    def in_memory(self, i):
        return len(self.steps) - self.capacity <= i < len(self.steps)

    def stack(self, i):
        step = self.steps[i]
        frames = []
        for back in range(self.k - 1, -1, -1):
            j = i - min(back, step["pos"])  # never before the episode's first step
            frames.append(self.steps[j]["frame"])
        return np.concatenate(frames, axis=0), [i - min(b, step["pos"]) for b in range(self.k - 1, -1, -1)]

    def valid(self, i):
        if not self.in_memory(i) or i + 1 >= len(self.steps):
            return False
        if self.steps[i + 1]["episode"] != self.steps[i]["episode"]:
            return False
        _, used = self.stack(i)
        return all(self.in_memory(j) for j in used)

    def target(self, i):
        """n-step reward, bootstrap discount, bootstrap index."""
        total, last, disc = 0.0, i, None
        for j in range(1, self.n + 1):
            t = i + j
            if t >= len(self.steps) or self.steps[t]["episode"] != self.steps[i]["episode"]:
                break
            total += self.gamma ** (j - 1) * self.steps[t]["reward"]
            last = t
            if self.steps[t]["terminal"]:
                disc = 0.0
                break
        if disc is None:
            disc = self.gamma ** (last - i)
        return total, disc, last
