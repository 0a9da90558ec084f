"""foodvision: machine vision for food inspection.

Two systems of the dissertation *Machine Vision Technology for Food Quality and Safety
Inspections* (chapters 4 and 5; docs/spec-notes.md), made real:

* the X-ray + laser range poultry line (:mod:`foodvision.camera`,
  :mod:`foodvision.rig`, :mod:`foodvision.xray`), and
* the backlit walnut shell/meat sorter (:mod:`foodvision.texture`,
  :mod:`foodvision.selection`, :mod:`foodvision.walnut`, :mod:`foodvision.sorter`),

with a digital twin of each rig in :mod:`foodvision.sim`.  Data flows one way:
source (simulator, recording, camera) -> pipeline -> decisions and reports.

Modules log through ``logging.getLogger(__name__)`` (the ``foodvision`` hierarchy);
as a library the package installs only a :class:`logging.NullHandler`, and the
command line sets up the handlers (:mod:`foodvision._log`).
"""

import logging as _logging

__version__ = "0.1.0"

_logging.getLogger(__name__).addHandler(_logging.NullHandler())

__all__ = ["__version__"]
