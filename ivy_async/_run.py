"""The run handle's import path: `Run` lives in the kernel (`ivy_async._kernel`), which owns a
run's whole life; the modules that name the handle import it from here."""

from __future__ import annotations

from ._kernel._run import Run as Run

__all__ = ["Run"]
