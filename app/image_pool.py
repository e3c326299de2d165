"""A reusable set of hidden GUI images: frames are sent once per plan and played by visibility.

viser keeps a remove message in its per-server message buffer for every GUI element ever
removed (so a tab that connects later replays the removal), so removing a plan's 32 flow
frames and re-adding the next plan's grew that buffer by about 40 messages per plan
(measured with ``gc.get_objects`` over 45 plans). Reusing the elements and setting their
image instead sends one update each, which viser's buffer replaces in place.

Frames drawn at the browser's size cost milliseconds each to draw and encode, and a plan has
32 flow frames and a dozen denoising steps: :meth:`ImagePool.fill_lazy` takes a drawing function
instead of the images, and each frame is drawn and sent the first time it is shown
(:meth:`ImagePool.ready`), so a plan is drawn as soon as its first frame is.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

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
        self._pending: dict[int, Callable[[], np.ndarray]] = {}  # frame k → its drawing, not sent yet

    def fill(self, images: Iterable[np.ndarray], labels: Iterable[str]) -> list[viser.GuiImageHandle]:
        """Put ``images`` (each (H, W, 3) uint8) into hidden elements, adding elements only when
        there are too few; returns the filled ones, in order (also :attr:`shown`)."""
        self.hide()
        out = [self._element(k, img, label) for k, (img, label) in enumerate(zip(images, labels))]
        self.shown = out
        return out

    def fill_lazy(self, n: int, draw: Callable[[int], np.ndarray], labels: Iterable[str]) -> list[viser.GuiImageHandle]:
        """As :meth:`fill` with n frames, frame k being ``draw(k)``, each drawn and sent by
        :meth:`ready` the first time it is shown."""
        self.hide()
        out = [self._element(k, None, label) for k, label in zip(range(n), labels)]
        self._pending = {k: (lambda k=k: draw(k)) for k in range(len(out))}
        self.shown = out
        return out

    def _element(self, k: int, img: np.ndarray | None, label: str) -> viser.GuiImageHandle:
        """Element k, hidden, labelled, with ``img`` (None: its image is set later)."""
        if k < len(self._elements):
            h = self._elements[k]
            if img is not None:
                h.image = img
            h.label = label
            return h
        with self.folder:
            first = img if img is not None else np.zeros((1, 1, 3), np.uint8)
            h = self.gui.add_image(first, label=label, format=self.fmt, visible=False, order=self.order)
        self._elements.append(h)
        return h

    def ready(self, handle: viser.GuiImageHandle) -> None:
        """Draw and send ``handle``'s frame if it is one of this fill's not drawn yet (no-op otherwise)."""
        k = next((i for i, h in enumerate(self.shown) if h is handle), None)
        draw = self._pending.pop(k, None) if k is not None else None
        if draw is not None:
            handle.image = draw()

    def hide(self) -> None:
        """Hide every element (they stay for the next :meth:`fill`)."""
        for h in self._elements:
            if h.visible:
                h.visible = False
        self.shown = []
        self._pending = {}
