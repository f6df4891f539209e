"""Replay: every match reproducible, every decision explained.

The robot logs every input it reads, every output it sets and every decision its scheduler
makes, in a WPILOG file (the format AdvantageScope opens, laid out as AdvantageKit lays it
out). Afterwards, on a laptop, the log is replayed through the same code: the recorded inputs
are fed back, the code recomputes every output and decision, and
[`compare`][ivy_async.replay.compare] names the first cycle where they differ.

>>> from ivy_async import replay
>>> @replay.inputs
... class ArmInputs:
...     angle: float = 0.0
...     at_limit: bool = False
>>> with replay.record("match.wpilog") as log:            # doctest: +SKIP
...     await robot_program(log)                          # on the robot
>>> with replay.replay("match.wpilog", output="replayed.wpilog") as log:   # doctest: +SKIP
...     await robot_program(log)                          # on a laptop
>>> print(replay.compare("match.wpilog", "replayed.wpilog"))              # doctest: +SKIP

From the shell: ``python -m ivy_async.replay robot.py match.wpilog``. Needs robotpy-wpiutil
(``pip install 'ivy-async[replay]'``). ``docs/replay.md`` tells the whole story.
"""

from __future__ import annotations

from ._compare import Comparison as Comparison
from ._compare import Divergence as Divergence
from ._compare import compare as compare
from ._determinism import check_deterministic as check_deterministic
from ._format import Decision as Decision
from ._format import ReplayError as ReplayError
from ._inputs import inputs as inputs
from ._log import Log as Log
from ._log import LogClock as LogClock
from ._log import record as record
from ._log import replay as replay
from ._plot import draw_timeline as draw_timeline

__all__ = (
    "Comparison",
    "Decision",
    "Divergence",
    "Log",
    "LogClock",
    "ReplayError",
    "check_deterministic",
    "compare",
    "draw_timeline",
    "inputs",
    "record",
    "replay",
)

for _name in __all__:
    _obj = globals()[_name]
    if getattr(_obj, "__module__", "").startswith("ivy_async.replay._"):
        _obj.__module__ = "ivy_async.replay"
del _name, _obj
