"""A reusable set of hidden GUI images: frames are sent once per plan and played by visibility.

viser keeps a remove message in its per-server message buffer for every GUI element ever
removed (so a tab that connects later replays the removal), so removing a plan's 32 flow
frames and re-adding the next plan's grew that buffer by about 40 messages per plan
(measured with ``gc.get_objects`` over 45 plans). Reusing the elements and setting their
image instead sends one update each, which viser's buffer replaces in place.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
import viser

__all__ = ["ImagePool"]


class ImagePool:
    """Hidden image elements in one GUI folder, filled per plan.

    Args:
        gui: the tab's GUI. folder: where the elements live. order: their GUI order.
        fmt: image encoding ("jpeg" or "png").
    """

    def __init__(self, gui: viser.GuiApi, folder: viser.GuiFolderHandle, order: float, fmt: str = "jpeg") -> None:
        self.gui, self.folder, self.order, self.fmt = gui, folder, order, fmt
        self._elements: list[viser.GuiImageHandle] = []
        self.shown: list[viser.GuiImageHandle] = []

    def fill(self, images: Iterable[np.ndarray], labels: Iterable[str]) -> list[viser.GuiImageHandle]:
        """Put ``images`` (each (H, W, 3) uint8) into hidden elements, adding elements only when
        there are too few; returns the filled ones, in order (also :attr:`shown`)."""
        self.hide()
        out = []
        for k, (img, label) in enumerate(zip(images, labels)):
            if k < len(self._elements):
                h = self._elements[k]
                h.image = img
                h.label = label
            else:
                with self.folder:
                    h = self.gui.add_image(img, label=label, format=self.fmt, visible=False, order=self.order)
                self._elements.append(h)
            out.append(h)
        self.shown = out
        return out

    def hide(self) -> None:
        """Hide every element (they stay for the next :meth:`fill`)."""
        for h in self._elements:
            if h.visible:
                h.visible = False
        self.shown = []
