"""A function of static tensors run as one CUDA graph: the host launches it with one call instead of hundreds.

At the preset's 256 envs the PPO update is bound by the host: each minibatch's forward, loss, backward,
gradient norms and clip are a few hundred small kernels, and launching them takes longer than the GPU needs
to run them. Captured once as a graph, a minibatch is one launch; so is a rollout step (the policy, the env's
Warp kernels launched on the capturing stream, the frozen encoder). What a graph may do is narrow: it replays
the same kernels on the same addresses, so the function must read only tensors whose storage stays put
(written in place before each call), write its results in place, and neither sync with the host nor change
shape. torch.cuda.graphs documents the rules.
"""

from __future__ import annotations

import contextlib
from typing import Callable

import torch


class CapturedCall:
    """``fn(*args)`` eagerly for the first ``warmup`` calls, then captured as a CUDA graph at the next and replayed from
    then on; with ``capture=False``, eagerly every time (the same function, so both paths do the same work).

    The warm-up calls run on a side stream, as torch.cuda.graphs asks: lazy initialisation on their first use
    (cuBLAS workspaces, autograd's per-device state) must happen before the capture, not inside it. They are
    real calls with their effects, like every call after them.
    """

    def __init__(self, fn: Callable[[], None], capture: bool, warmup: int = 3, device: torch.device | str | None = None,
                 generators: tuple[torch.Generator, ...] = ()):
        self.fn, self.capture, self.warmup = fn, capture, warmup
        # random generators other than the default one that fn draws from: registered with the graph, each replay
        # advances them as the eager calls would, so both paths draw the same numbers
        self.generators = tuple(generators)
        self.device = torch.device(device) if device is not None else None  # None: the current CUDA device
        self.calls = 0
        self.graph: torch.cuda.CUDAGraph | None = None

    @property
    def captured(self) -> bool:
        """Whether calls now replay the graph."""
        return self.graph is not None

    def __call__(self, *args) -> None:
        """``fn(*args)``, or a replay of its graph. A replay ignores ``args``: they may steer only what the captured
        work does not depend on (the trainer's rollout step takes the host's step number for its eager writes)."""
        if not self.capture:
            self.calls += 1
            self.fn(*args)
            return
        # streams, the capture and the replays belong to the device the tensors live on, which need not be the
        # current one (a replay goes to the current device's stream)
        with torch.cuda.device(self.device) if self.device is not None else contextlib.nullcontext():
            if self.graph is not None:
                self.graph.replay()
                return
            self.calls += 1
            if self.calls <= self.warmup:
                side = torch.cuda.Stream()
                side.wait_stream(torch.cuda.current_stream())
                with torch.cuda.stream(side):
                    self.fn(*args)
                torch.cuda.current_stream().wait_stream(side)
                return
            graph = torch.cuda.CUDAGraph()
            for generator in self.generators:
                graph.register_generator_state(generator)
            # records the kernels without running them; thread_local, since other threads may use CUDA meanwhile
            # (the episode recorder's writer waits on its copies' events) and only this thread's calls are captured
            with torch.cuda.graph(graph, capture_error_mode="thread_local"):
                self.fn(*args)
            self.graph = graph
            graph.replay()
