"""The shared check of a bad value's refusal: a command that ends in one line, before Ray starts."""

from __future__ import annotations

import pytest
import ray

from bnash.cli import main


def fails_in_one_line(args: list[str], message: str) -> str:
    """Run ``bnash <args>``; assert it exits with one line holding ``message``, no traceback, and
    without starting (or stopping) Ray. Returns the line."""
    was_running = ray.is_initialized()
    with pytest.raises(SystemExit) as err:
        main(args)
    text = str(err.value)
    assert message in text, text
    assert "\n" not in text.strip() and "Traceback" not in text  # one line
    assert ray.is_initialized() == was_running  # no Ray was started for it
    return text
