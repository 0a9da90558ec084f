"""foodvision: machine vision for food inspection.

Two systems from Chen's dissertation (chapters 4 and 5), made real:

* the X-ray + laser range poultry line (:mod:`foodvision.camera`,
  :mod:`foodvision.rig`, :mod:`foodvision.xray`), and
* the backlit walnut shell/meat sorter (:mod:`foodvision.texture`,
  :mod:`foodvision.selection`, :mod:`foodvision.walnut`, :mod:`foodvision.sorter`),

with a digital twin of each rig in :mod:`foodvision.sim`.  Data flows one way:
source (simulator, recording, camera) -> pipeline -> decisions and reports.
"""

__version__ = "0.1.0"

__all__ = ["__version__"]
