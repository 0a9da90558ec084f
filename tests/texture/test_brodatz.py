"""Real data: the rotated Brodatz tiles (train at 0 degrees, test at 30 and 60 degrees)."""

import numpy as np
from _brodatz import brodatz  # noqa: F401  (fixture)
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
    # standardised RBF SVM; C and gamma by 4-fold CV on the 0-degree tiles only
    grid = GridSearchCV(make_pipeline(StandardScaler(), SVC(kernel="rbf")),
                        {"svc__C": [1, 10, 100, 1000], "svc__gamma": [1e-3, 3e-3, 1e-2, 3e-2]},
                        cv=StratifiedKFold(4, shuffle=True, random_state=0))
    grid.fit(X[train], classes[train])
    for angle in (30, 60):
        sel = angles == angle
        acc = float(np.mean(grid.predict(X[sel]) == classes[sel]))
        assert acc >= TOL["texture_brodatz_min_accuracy"], (angle, acc, grid.best_params_)
