"""Publish/subscribe between the tuner and its views: TunerApp emits, the panels subscribe."""
from __future__ import annotations

import sys
from collections import defaultdict
from typing import Any, Callable

TOPICS = (
    "settings",  # () the settings changed wholesale (preset load, reset, best loaded): copy them to widgets
    "dirty",     # (text) whether the settings still equal the loaded preset
    "changes",   # (markdown table, (undo steps, redo steps)) what differs from the preset
    "summary",   # (markdown) the run summary
    "status",    # (text) playback status line ('' clears it)
    "clock",     # (time markdown, metrics markdown) ten times a second
    "record",    # (rollout or None, t) the record and playback time, five times a second (plots)
    "final",     # (rollout) the full run of the current settings has finished
    "reference",  # (rollout or None) a run pinned as B for comparison, or none
    "optimise",  # (Progress, text) the optimisation's state
    "rerun",     # (markdown) the Rerun viewer's link
    "robustness",  # (markdown) the largest push the gait survives (app.ui.robustness)
    "step_check",  # (markdown) how the run lasts at the step sweep's time steps (app.ui.step_check)
    "tick",      # () three times a second: views put back widgets that disagree with the server
    "muscle",    # (markdown) the muscle last clicked in the 3D view
)


class Events:
    """Topic -> subscribers, called in order on the emitting thread; a failing subscriber is
    reported in one line and does not stop the others."""

    def __init__(self):
        self._subs: dict[str, list[Callable[..., Any]]] = defaultdict(list)

    def subscribe(self, topic: str, fn: Callable[..., Any]) -> None:
        if topic not in TOPICS:
            raise KeyError(f"unknown topic {topic!r}")
        self._subs[topic].append(fn)

    def emit(self, topic: str, *args: Any) -> None:
        for fn in self._subs.get(topic, ()):
            try:
                fn(*args)
            except Exception as e:  # noqa: BLE001 - one view must not break the others
                print(f"reflexgait: {topic} subscriber failed: {type(e).__name__}: {e}", file=sys.stderr)
