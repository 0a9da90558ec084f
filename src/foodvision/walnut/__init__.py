"""Backlit walnut shell/meat separation (dissertation chapter 5).

Subpackage layout
-----------------
labels        : sample types, class labels and their integers (:func:`label_to_int`)
dataset       : the folder format (PNG + labels.csv + dataset.json), loader and writer
segmentation  : fragments against the bright backlight (Otsu, morphology, hole filling)
roc           : shell recall against meat loss over every threshold (:func:`roc_curve`)
cv            : stratified splits and the cross-validation of C and gamma
protocol      : the evaluation protocol of section 5.5 (tables 5.3-5.5, fig. 5.8)
model         : the trained, safely stored shell/meat model (:class:`WalnutModel`)
report        : HTML report and figures of an evaluation
cli           : ``foodvision walnut synth | evaluate | train | classify``

The synthetic image source is :mod:`foodvision.sim.walnut`.  See docs/walnut.md.
Modules import downward only (labels, roc, cv below protocol and model; neither of
those two imports the other).  Submodules are imported on use
(``from foodvision.walnut.model import WalnutModel``).
"""
