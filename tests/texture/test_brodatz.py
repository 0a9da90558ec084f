"""Real data: the rotated Brodatz tiles (train at 0 degrees, test at 30 and 60 degrees)."""

import numpy as np
from _texture_brodatz import brodatz  # noqa: F401  (fixture)
from sklearn.model_selection import GridSearchCV, StratifiedKFold
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import StandardScaler
from sklearn.svm import SVC
from tolerances import TOL

from foodvision.texture import extract_batch


def test_rbf_svm_trained_at_0_deg_classifies_30_and_60_deg(brodatz):
    images, classes, angles = brodatz
    X = extract_batch(images, n_jobs=2)
    train = angles == 0
    # standardised RBF SVM; C and gamma by 4-fold CV on the 0-degree tiles only, on the usual
    # half-decade grid (C 0.1 .. 1e4, gamma 1e-4 .. 1); ties (CV accuracy saturates at 100 %)
    # go to the first, i.e. smallest C, then smallest gamma
    grid = GridSearchCV(make_pipeline(StandardScaler(), SVC(kernel="rbf")),
                        {"svc__C": np.logspace(-1, 4, 11), "svc__gamma": np.logspace(-4, 0, 9)},
                        cv=StratifiedKFold(4, shuffle=True, random_state=0))
    grid.fit(X[train], classes[train])
    for angle in (30, 60):
        sel = angles == angle
        acc = float(np.mean(grid.predict(X[sel]) == classes[sel]))
        assert acc >= TOL["texture_brodatz_min_accuracy"], (angle, acc, grid.best_params_)
