"""A figure as data: the table it shows and the function that draws it.

Computations return :class:`Plot` objects, not live matplotlib figures; a figure is drawn only
where the results are written (a run folder, the report), so computing never imports matplotlib.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:   # pandas loads where a table is built: a fast `spatialpend sweep --help`
    import pandas as pd


@dataclass(frozen=True)
class Plot:
    """``draw(data) -> matplotlib Figure``; ``data`` is the table the figure shows; ``caption``
    says what it shows, in a sentence or two (the report prints it under the figure)."""

    data: pd.DataFrame
    draw: Callable[[pd.DataFrame], Any]
    caption: str = ""

    def figure(self):
        return self.draw(self.data)


def drawn_by(name: str, *, module: str = "paper", **options: Any) -> Callable[[pd.DataFrame], Any]:
    """``figures.<module>.<name>(data, **options)``; matplotlib is imported only when a figure is drawn."""
    def draw(data: pd.DataFrame):
        figures = importlib.import_module(f"{__package__}.{module}")
        return getattr(figures, name)(data, **options)
    return draw
