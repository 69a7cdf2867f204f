"""Datasets and joint sets.

``MultiViewDataset(root, split)`` and ``collate`` (``adafuse.data.dataset``) load generated folders and official
Occlusion-Person-style annotations; ``adafuse generate`` (``adafuse.data.generate``) makes the folders.
"""

from adafuse.data.joints import OCCLUSION_PERSON, OCCLUSION_PERSON_BONES, OCCLUSION_PERSON_FLIP

__all__ = ["OCCLUSION_PERSON", "OCCLUSION_PERSON_BONES", "OCCLUSION_PERSON_FLIP", "MultiViewDataset", "collate"]


def __getattr__(name: str):
    # lazy: importing adafuse.data stays light (no torch Dataset machinery until used)
    if name in ("MultiViewDataset", "collate"):
        from adafuse.data import dataset

        return getattr(dataset, name)
    raise AttributeError(name)
