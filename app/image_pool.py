"""A reusable set of hidden GUI images: frames are sent once per plan and played by visibility.

viser keeps a remove message in its per-server message buffer for every GUI element ever
removed (so a tab that connects later replays the removal), so removing a plan's 32 flow
frames and re-adding the next plan's grew that buffer by about 40 messages per plan
(measured with ``gc.get_objects`` over 45 plans). Reusing the elements and setting their
image instead sends one update each, which viser's buffer replaces in place.

Frames drawn at the browser's size cost milliseconds each to draw and encode, and a plan has
32 flow frames and a dozen denoising steps: :meth:`ImagePool.fill` can take a drawing function
instead of the images, and then each frame is drawn and sent the first time it is shown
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

    def fill(
        self, images: Iterable[np.ndarray] | tuple[int, Callable[[int], np.ndarray]], labels: Iterable[str]
    ) -> list[viser.GuiImageHandle]:
        """Put ``images`` (each (H, W, 3) uint8) into hidden elements, adding elements only when
        there are too few; returns the filled ones, in order (also :attr:`shown`).

        ``images`` may be ``(n, draw)`` instead: n frames, frame k being ``draw(k)``, each drawn
        and sent by :meth:`ready` when it is first shown."""
        self.hide()
        self._pending = {}
        if isinstance(images, tuple) and len(images) == 2 and callable(images[1]):
            n, draw = images
            images = (None for _ in range(n))
        else:
            draw = None
        out = []
        for k, (img, label) in enumerate(zip(images, labels)):
            if img is None:
                self._pending[k] = lambda k=k: draw(k)
            if k < len(self._elements):
                h = self._elements[k]
                if img is not None:
                    h.image = img
                h.label = label
            else:
                with self.folder:
                    first = img if img is not None else np.zeros((1, 1, 3), np.uint8)
                    h = self.gui.add_image(first, label=label, format=self.fmt, visible=False, order=self.order)
                self._elements.append(h)
            out.append(h)
        self.shown = out
        return out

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
