"""scikit-learn's estimator checks for the selectors (no expected failures needed).

``SVMRFE`` carries the ``poor_score`` classifier tag, exactly as scikit-learn's
own ``RFE``: by default it drops half of the features whatever their use, so the
generic "accuracy > 0.83 on 2-feature blobs" bar (with one feature left) does not
apply.  ``SVMRFECV`` picks its number of features and passes that bar as is.
"""

from sklearn.utils.estimator_checks import parametrize_with_checks

from foodvision.selection import SVMRFE, SVMRFECV


@parametrize_with_checks([
    SVMRFE(),
    SVMRFE(kernel="linear", step=0.5, n_features_to_select=0.5),
    SVMRFE(gamma=0.5, n_features_to_select=1.0),
    SVMRFECV(cv=3),
])
def test_sklearn_compatible(estimator, check):
    check(estimator)
