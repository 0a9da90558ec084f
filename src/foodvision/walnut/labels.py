"""The sample types of the walnut data and their class labels (table 5.1, fig. 5.1).

These belong to the dataset format: ``labels.csv`` may carry a ``subtype`` column
with one of :data:`SUBTYPES`, and its ``label`` must then be the subtype's class
in :data:`LABEL_OF_SUBTYPE`.  The synthetic source (:mod:`foodvision.sim.walnut`)
draws fragments of these types; the pipeline reads only the labels.
"""

from __future__ import annotations

__all__ = ["LABELS", "SUBTYPES", "LABEL_OF_SUBTYPE"]

#: The two classes of the sorter, in the order of the models' ``classes_``.
LABELS: tuple[str, ...] = ("meat", "shell")

#: The four sample types of table 5.1 / fig. 5.1.
SUBTYPES: tuple[str, ...] = ("light_meat", "dark_meat", "shell_inner", "shell_outer")

#: Class label of each subtype.
LABEL_OF_SUBTYPE: dict[str, str] = {
    "light_meat": "meat", "dark_meat": "meat", "shell_inner": "shell", "shell_outer": "shell",
}
