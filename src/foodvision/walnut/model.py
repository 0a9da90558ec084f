"""The trained shell/meat model: selected features, scaler, SVM, operating points.

A :class:`WalnutModel` holds the names of the texture features it uses (the
SVM-RFE selection, section 5.4.2), the :class:`~sklearn.preprocessing.StandardScaler`
fitted on those features of the training set, the RBF
:class:`~sklearn.svm.SVC`, and out-of-fold decision scores of the training set
with their labels, from which an operating point (a threshold for a target
shell recall) is chosen without touching the training fit.

Decision convention: the positive class is **shell** (what a sorter rejects).
``decision_function_features`` returns the SVM decision value; a score
``>= threshold`` means shell (default threshold 0, the SVM's own boundary).  Integer labels are
1 = shell, 0 = meat.

File format (``save``/``load``): one skops file (``.skops``), format
``foodvision.walnut.model`` version 2, loaded with an explicit list of trusted
types (:data:`TRUSTED_TYPES`); anything else in the file is refused before
anything is built (skops never unpickles).  The file records the model's
:attr:`~WalnutModel.sha256`, checked on loading: an edited or damaged file is
refused.  The file also records the SVM's numeric ``gamma`` under ``"gamma"``
(needed when the SVC's own parameter is ``"scale"`` or ``"auto"``); a version 2
file without that key is read with the SVC's numeric ``gamma`` (same model,
same hash), and readers that do not know the key ignore it.
:attr:`WalnutModel.sha256` is a hash of the model's content (names,
parameters and arrays in a canonical byte layout), identical before saving and
after loading, for audit logs.

Signature: :meth:`WalnutModel.save` signs the content hash with the writer's
Ed25519 key (:mod:`foodvision.io.signing`; ``--key``, ``$FOODVISION_KEY`` or
``~/.config/foodvision/signing.key``) and records the signature and the
signer's public key (keys ``"signature"``, ``"signer_public_key"``).  The hash
check alone only catches damage: an edited model whose hash was recomputed
passes it, but not the signature check of :meth:`WalnutModel.load` with
``require_signature=True`` against a trusted key (what ``walnut classify`` and
``walnut sort`` do unless ``--allow-unsigned``).
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from foodvision import texture
from foodvision._validation import as_float_array
from foodvision.io.atomic import atomic_write_bytes
from foodvision.selection import SVMRFE
from foodvision.texture import FEATURE_NAMES
from foodvision.walnut._kernels import svc_decision, svc_gamma
from foodvision.walnut.cv import DEFAULT_C_GRID, DEFAULT_G_GRID, cv_select
from foodvision.walnut.labels import CLASS_NAMES, label_to_int
from foodvision.walnut.roc import roc_curve

__all__ = ["WalnutModel", "train_model", "TRUSTED_TYPES", "MODEL_FORMAT", "MODEL_FORMAT_VERSION",
           "CLASS_NAMES", "label_to_int"]

MODEL_FORMAT = "foodvision.walnut.model"
#: 2: the file records its content hash (``sha256``), checked on loading (1 did not).
MODEL_FORMAT_VERSION = 2

#: Domain label of a model's signature (what is signed: ``"foodvision-model-v1\\n" + sha256``).
SIGNATURE_DOMAIN = "foodvision-model-v1"

#: The only types a model file may contain (every node of its skops schema is checked).
TRUSTED_TYPES: list[str] = [
    "sklearn.preprocessing._data.StandardScaler",
    "sklearn.svm._classes.SVC",
    "numpy.ndarray",
    "numpy.dtype",
    "numpy.float64",
    "numpy.int64",
    "numpy.int32",
    "builtins.dict",
    "builtins.list",
    "builtins.tuple",
    "builtins.str",
    "builtins.int",
    "builtins.float",
    "builtins.bool",
    "builtins.NoneType",
]


def _types_in_file(data: bytes) -> set[str]:
    """Every ``module.class`` named in a skops file's schema (not only those skops distrusts)."""
    import io
    import zipfile

    with zipfile.ZipFile(io.BytesIO(data)) as z:
        schema = json.loads(z.read("schema.json"))
    found: set[str] = set()

    def walk(node: Any) -> None:
        if isinstance(node, dict):
            if "__class__" in node:
                found.add(f"{node.get('__module__')}.{node['__class__']}")
            for v in node.values():
                walk(v)
        elif isinstance(node, list):
            for v in node:
                walk(v)

    walk(schema)
    return found


def _check_gamma(svc: Any, gamma: float | None) -> float | None:
    """The numeric gamma of ``svc``: its own if numeric (``gamma`` must then be None or equal), else ``gamma``
    checked against the SVC's decision function on its support vectors.  None for a non-RBF SVC whose
    gamma is a string and none was given (its own ``decision_function`` is used, gamma is not needed)."""
    own_param = getattr(svc, "gamma", None)
    if own_param is None or (isinstance(own_param, str) and gamma is None
                             and getattr(svc, "kernel", "rbf") != "rbf"):
        return None
    if not isinstance(own_param, str):
        own = svc_gamma(svc)
        if gamma is not None and float(gamma) != own:
            raise ValueError(f"gamma={gamma!r} differs from the svc's own gamma {own!r}; omit it")
        return own
    if gamma is None:
        raise ValueError(f"svc.gamma is {svc.gamma!r}, which depends on the training data: pass gamma, the value "
                         "resolved at fit time (foodvision.selection.resolve_gamma(svc.gamma, X_train_scaled))")
    g = float(gamma)
    if not (np.isfinite(g) and g > 0):
        raise ValueError(f"gamma must be a positive finite number, got {gamma!r}")
    if getattr(svc, "kernel", None) == "rbf" and hasattr(svc, "support_vectors_"):
        sv = svc.support_vectors_[:8]
        ref = np.asarray(svc.decision_function(sv), np.float64)
        if ref.ndim == 1 and not np.allclose(svc_decision(svc, sv, g), ref, rtol=1e-7, atol=1e-9):
            raise ValueError(f"gamma={gamma!r} does not reproduce the svc's decision function: give the gamma "
                             f"its {svc.gamma!r} resolved to on the (scaled) training data")
    return g


class WalnutModel:
    """A trained shell/meat classifier on a subset of the 56 texture features.

    Parameters
    ----------
    feature_names : sequence of str
        The features the SVM uses, in column order; a subset of
        :data:`foodvision.texture.FEATURE_NAMES` (:func:`train_model` keeps
        them in that order; their SVM-RFE order is in
        ``metadata["rfe_order_best_first"]``).
    scaler : sklearn.preprocessing.StandardScaler
        Fitted on the training set's values of exactly these features.
    svc : sklearn.svm.SVC
        Fitted on the scaled features with labels 0 (meat) and 1 (shell).
    oof_scores, oof_labels : array-like of shape (n,), optional
        Out-of-fold decision values of the training samples and their int
        labels; used to choose operating points (:meth:`threshold_for_shell_recall`).
    mm_per_px : float
        Resolution of the training images (features are not scale invariant:
        classify images of the same resolution).
    metadata : dict, optional
        JSON-able provenance (training data, C, gamma, CV results...).
    gamma : float, optional
        The RBF width the ``svc`` was fitted with.  Needed only when
        ``svc.gamma`` is ``"scale"`` or ``"auto"``, which depend on the training
        data (resolve it at fit time with
        :func:`foodvision.selection.resolve_gamma` on the scaled training
        features); it is checked against the SVC's own decision function.
        With a numeric ``svc.gamma`` (what :func:`train_model` fits) it must be
        omitted or equal.

    Attributes
    ----------
    gamma : float or None
        The numeric RBF width of the SVM (``K = exp(-gamma |a - b|^2)`` on
        standardised features); None only for a non-RBF SVC whose ``gamma``
        parameter is a string.
    """

    def __init__(self, feature_names: Sequence[str], scaler: Any, svc: Any, *, oof_scores: Any = None,
                 oof_labels: Any = None, mm_per_px: float = 0.2, metadata: dict | None = None,
                 gamma: float | None = None) -> None:
        names = tuple(str(n) for n in feature_names)
        if not names:
            raise ValueError("feature_names must name at least one feature")
        if len(set(names)) != len(names):
            raise ValueError(f"feature_names must be distinct, got {names}")
        if getattr(scaler, "n_features_in_", len(names)) != len(names):
            raise ValueError(f"scaler was fitted on {scaler.n_features_in_} features but feature_names has "
                             f"{len(names)}")
        if getattr(svc, "n_features_in_", len(names)) != len(names):
            raise ValueError(f"svc was fitted on {svc.n_features_in_} features but feature_names has {len(names)}")
        if list(getattr(svc, "classes_", [0, 1])) != [0, 1]:
            raise ValueError(f"svc must be fitted on labels 0 (meat) and 1 (shell), got classes {svc.classes_}")
        self.feature_names = names
        self.scaler = scaler
        self.svc = svc
        self.gamma = _check_gamma(svc, gamma)
        self.mm_per_px = float(mm_per_px)
        self.metadata = dict(metadata or {})
        if (oof_scores is None) != (oof_labels is None):
            raise ValueError("give both oof_scores and oof_labels, or neither")
        if oof_scores is not None:
            self.oof_scores = as_float_array(oof_scores, "oof_scores", ndim=1)
            self.oof_labels = label_to_int(oof_labels, "oof_labels")
            if self.oof_scores.shape != self.oof_labels.shape:
                raise ValueError(f"oof_scores {self.oof_scores.shape} and oof_labels {self.oof_labels.shape} "
                                 "must have the same length")
        else:
            self.oof_scores = self.oof_labels = None
        self._sha: str | None = None
        #: signer's public key (hex) of the file this model was loaded from (None: unsigned or not loaded)
        self.signer_public_key: str | None = None
        #: "unsigned", "valid" (by a trusted key), "self-consistent" (no trusted key checked), "untrusted",
        #: "invalid" (the signature does not match the content: an edited model) or None (not loaded)
        self.signature_status: str | None = None

    @property
    def signer(self) -> str | None:
        """Fingerprint of the key that signed the loaded file (:func:`foodvision.io.signing.fingerprint`)."""
        from foodvision.io.signing import fingerprint

        return fingerprint(self.signer_public_key) if self.signer_public_key else None

    # ------------------------------------------------------------------ scoring
    @property
    def n_features(self) -> int:
        """Number of features the SVM uses."""
        return len(self.feature_names)

    def decision_function_features(self, F: Any) -> np.ndarray:
        """SVM decision values (> 0: shell) of raw feature rows.

        Parameters
        ----------
        F : array-like, shape (n, n_features)
            Values of :attr:`feature_names`, in that order, unscaled; or shape
            (n, 56) with all features in :data:`foodvision.texture.FEATURE_NAMES`
            order (the selected columns are taken; for a model of all 56
            features in that order the two readings coincide).

        Returns
        -------
        ndarray of float64, shape (n,)
        """
        F = as_float_array(F, "F", ndim=2)
        if F.shape[1] == len(FEATURE_NAMES) and self.feature_names != tuple(FEATURE_NAMES) \
                and set(self.feature_names) <= set(FEATURE_NAMES):
            F = F[:, [FEATURE_NAMES.index(n) for n in self.feature_names]]
        elif F.shape[1] != self.n_features:
            raise ValueError(f"F must have {self.n_features} columns ({', '.join(self.feature_names)}) or "
                             f"{len(FEATURE_NAMES)} (all features); got {F.shape[1]}")
        if F.shape[0] == 0:
            return np.zeros(0)
        if self.svc.kernel != "rbf":
            return np.asarray(self.svc.decision_function(self.scaler.transform(F)), dtype=np.float64)
        # the RBF decision from the support vectors in numpy: equal to
        # svc.decision_function (tested) without scikit-learn's per-call overhead,
        # which dominates for the small batches of a sorter
        sc = self.scaler
        Z = F - sc.mean_ if sc.mean_ is not None else F
        if sc.scale_ is not None:
            Z = Z / sc.scale_
        return svc_decision(self.svc, Z, self.gamma)

    def features(self, images: Sequence[np.ndarray], masks: Sequence[np.ndarray] | None = None,
                 n_jobs: int = 1) -> np.ndarray:
        """The selected features of fragments (only their work is done).

        Parameters
        ----------
        images, masks, n_jobs
            As in :meth:`score_fragments`.

        Returns
        -------
        ndarray of float64, shape (n, n_features)
        """
        return np.asarray(texture.extract_batch(list(images), None if masks is None else list(masks),
                                        features=list(self.feature_names), n_jobs=n_jobs), dtype=np.float64)

    def score_fragments(self, images: Sequence[np.ndarray], masks: Sequence[np.ndarray] | None = None,
                        n_jobs: int = 1) -> np.ndarray:
        """Decision values of fragment images, computing only the selected features.

        Parameters
        ----------
        images : sequence of uint8 arrays (H_i, W_i)
        masks : sequence of bool arrays (H_i, W_i), optional
            Foreground of each image (e.g. from
            :func:`foodvision.walnut.segmentation.segment_largest`); None uses
            the whole image.
        n_jobs : int
            Passed to :func:`foodvision.texture.extract_batch`.

        Returns
        -------
        ndarray of float64, shape (n,); > threshold means shell.
        """
        if len(images) == 0:
            return np.zeros(0)
        return self.decision_function_features(self.features(images, masks, n_jobs))

    def predict_features(self, F: Any, threshold: float = 0.0) -> np.ndarray:
        """Int labels (1 = shell) of raw feature rows: 1 where the score is >= ``threshold``.

        Parameters
        ----------
        F : array-like, shape (n, n_features) or (n, 56)
            As in :meth:`decision_function_features`.
        threshold : float

        Returns
        -------
        ndarray of int64, shape (n,)

        Notes
        -----
        ``>=`` as in :meth:`roc`, :meth:`threshold_for_shell_recall` and
        :meth:`operating_point`, so a threshold chosen for a target recall
        keeps the shell whose score defines it.
        """
        return (self.decision_function_features(F) >= threshold).astype(np.int64)

    # ------------------------------------------------------------------ operating points
    def roc(self) -> dict[str, np.ndarray]:
        """Shell recall and meat loss against the threshold, from the out-of-fold scores.

        Returns
        -------
        dict with arrays ``threshold`` (descending, first +inf), ``shell_recall``
        (fraction of shells with score >= threshold) and ``meat_loss``
        (fraction of meat with score >= threshold).
        """
        if self.oof_scores is None:
            raise ValueError("this model has no out-of-fold scores; train it with train_model() to get a ROC")
        return roc_curve(self.oof_scores, self.oof_labels)

    def threshold_for_shell_recall(self, target: float) -> float:
        """Largest threshold whose out-of-fold shell recall is >= ``target``.

        Reject (call shell) a fragment when its score is >= the returned
        threshold.  The estimate comes from ``len(oof_scores)`` training
        samples: a target above ``1 - 1/n_shell`` is met on them by the lowest
        shell score and is not a guarantee on new data.

        Parameters
        ----------
        target : float in (0, 1]

        Returns
        -------
        float
        """
        t = float(target)
        if not 0.0 < t <= 1.0:
            raise ValueError(f"target shell recall must be in (0, 1], got {target!r}")
        roc = self.roc()
        ok = np.flatnonzero(roc["shell_recall"] >= t - 1e-12)
        return float(roc["threshold"][ok[0]])

    def operating_point(self, threshold: float) -> dict[str, float]:
        """Out-of-fold shell recall and meat loss when rejecting at score >= ``threshold``.

        Parameters
        ----------
        threshold : float

        Returns
        -------
        dict
            ``threshold``, ``shell_recall`` and ``meat_loss`` (fractions).
        """
        s, y = self.oof_scores, self.oof_labels
        if s is None:
            raise ValueError("this model has no out-of-fold scores")
        rej = s >= threshold
        return {"threshold": float(threshold), "shell_recall": float(rej[y == 1].mean()),
                "meat_loss": float(rej[y == 0].mean())}

    # ------------------------------------------------------------------ persistence
    def _state(self) -> dict[str, Any]:
        return {
            "format": MODEL_FORMAT, "format_version": MODEL_FORMAT_VERSION,
            "feature_names": list(self.feature_names), "scaler": self.scaler, "svc": self.svc,
            "oof_scores": self.oof_scores, "oof_labels": self.oof_labels,
            "mm_per_px": self.mm_per_px, "metadata_json": json.dumps(self.metadata, sort_keys=True, default=str),
            "gamma": None if self.gamma is None else float(self.gamma), "sha256": self.sha256,
        }

    @property
    def sha256(self) -> str:
        """Hex SHA-256 of the model's content (canonical; stable across save/load).

        Covers the feature names, C, gamma, kernel, resolution, every fitted
        array of the scaler and the SVC, and the out-of-fold scores and
        labels; not the free-form ``metadata``.
        """
        if self._sha is None:
            h = hashlib.sha256()
            svc, sc = self.svc, self.scaler
            head = {"format": MODEL_FORMAT, "version": MODEL_FORMAT_VERSION, "features": list(self.feature_names),
                    "C": float(svc.C), "gamma": svc.gamma if self.gamma is None else float(self.gamma),
                    "kernel": svc.kernel,
                    "mm_per_px": self.mm_per_px}
            h.update(json.dumps(head, sort_keys=True).encode())
            # every fitted array of the scaler and the SVC (libsvm's private copies included)
            arrays = [(f"{obj}.{k}", v) for obj, est in (("scaler", sc), ("svc", svc))
                      for k, v in sorted(vars(est).items()) if isinstance(v, np.ndarray)]
            arrays += [("oof_scores", self.oof_scores), ("oof_labels", self.oof_labels)]
            for key, arr in arrays:
                a = np.zeros(0) if arr is None else np.ascontiguousarray(arr)
                h.update(f"{key}:{a.dtype.str}:{a.shape}".encode())
                h.update(a.tobytes())
            self._sha = h.hexdigest()
        return self._sha

    def save(self, path: str | os.PathLike, *, overwrite: bool = False, key: Any = "default") -> Path:
        """Write the model to a skops file atomically (error if it exists unless ``overwrite``), signed.

        Parameters
        ----------
        path : path-like
        overwrite : bool
        key : "default", path-like, Ed25519PrivateKey or None
            Signing key (:func:`foodvision.io.signing.resolve_key`): ``"default"``
            is ``$FOODVISION_KEY`` or ``~/.config/foodvision/signing.key``,
            created (0600) on first use; None writes an unsigned file.

        Returns
        -------
        Path
            The written file.

        Raises
        ------
        FileExistsError
            ``path`` exists and ``overwrite`` is False.
        """
        import skops.io as sio

        from foodvision.io import signing

        state = self._state()
        k, _ = signing.resolve_key(key)
        if k is not None:
            state["signature"] = signing.sign_digest(k, SIGNATURE_DOMAIN, self.sha256)
            state["signer_public_key"] = signing.public_key_hex(k)
        return atomic_write_bytes(path, sio.dumps(state), overwrite=overwrite)

    @classmethod
    def load(cls, path: str | os.PathLike, *, require_signature: bool = False,
             trusted_keys: Sequence[str] | None = None) -> WalnutModel:
        """Read a model written by :meth:`save`, trusting only :data:`TRUSTED_TYPES`.

        Parameters
        ----------
        path : path-like
        require_signature : bool
            Refuse a model that is unsigned, whose signature does not match its
            content, or that is signed by a key outside ``trusted_keys``.  False
            (default): load it and say what was found in :attr:`signature_status`.
        trusted_keys : sequence of str, optional
            Public keys (hex) to trust; default the local signing key's public
            half (:func:`foodvision.io.signing.local_trusted_keys`).

        Raises
        ------
        FileNotFoundError, ValueError
            Missing file; not a model file; another format version; a type in
            the file outside the trusted list (the file is not loaded); a
            damaged member; content that does not match the SHA-256 recorded
            at saving (:attr:`sha256`: an edited or corrupted file); with
            ``require_signature``, a missing, wrong or untrusted signature.
        """
        import skops.io as sio

        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"model file '{path}' does not exist")
        data = path.read_bytes()
        try:
            present = _types_in_file(data) | set(sio.get_untrusted_types(data=data))
        except Exception as exc:
            raise ValueError(f"'{path}' is not a foodvision model file (skops): {exc}") from None
        extra = sorted(present - set(TRUSTED_TYPES))
        if extra:
            raise ValueError(f"refusing to load '{path}': it contains types outside the trusted list: {extra}")
        try:
            state = sio.loads(data, trusted=TRUSTED_TYPES)
        except Exception as exc:  # a damaged member (array, schema) of an otherwise valid zip
            raise ValueError(f"'{path}' is a damaged model file ({type(exc).__name__}: {exc})") from None
        if not isinstance(state, dict) or state.get("format") != MODEL_FORMAT:
            raise ValueError(f"'{path}' is not a foodvision walnut model (format {MODEL_FORMAT!r} expected)")
        if state.get("format_version") != MODEL_FORMAT_VERSION:
            raise ValueError(f"'{path}' has model format version {state.get('format_version')!r}; this foodvision "
                             f"reads version {MODEL_FORMAT_VERSION}: retrain with `foodvision walnut train`")
        from sklearn.preprocessing import StandardScaler
        from sklearn.svm import SVC

        if not isinstance(state["scaler"], StandardScaler) or not isinstance(state["svc"], SVC):
            raise ValueError(f"'{path}': scaler/svc entries have unexpected types")
        try:
            model = cls(state["feature_names"], state["scaler"], state["svc"], oof_scores=state["oof_scores"],
                        oof_labels=state["oof_labels"], mm_per_px=state["mm_per_px"],
                        metadata=json.loads(state["metadata_json"]), gamma=state.get("gamma"))
            recorded = state["sha256"]
            actual = model.sha256
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise ValueError(f"'{path}' is not a complete foodvision walnut model ({type(exc).__name__}: {exc}); "
                             "retrain it with `foodvision walnut train`") from None
        if recorded != actual:
            raise ValueError(f"'{path}' has been altered or damaged: its content hashes to {actual[:16]}..., "
                             f"not the recorded {str(recorded)[:16]}...; retrain it or restore the original")
        model._check_signature(path, state, require_signature, trusted_keys)
        return model

    def _check_signature(self, path: Path, state: dict, require: bool, trusted: Sequence[str] | None) -> None:
        from foodvision.io import signing

        sig, pub = state.get("signature"), state.get("signer_public_key")
        if not isinstance(sig, str) or not isinstance(pub, str):
            self.signature_status = "unsigned"
        else:
            self.signer_public_key = pub
            if not signing.check_digest_signature(pub, sig, SIGNATURE_DOMAIN, self.sha256):
                self.signature_status = "invalid"
            elif trusted is None and not require:
                self.signature_status = "self-consistent"
            else:
                keys = {k.lower() for k in (signing.local_trusted_keys() if trusted is None else trusted)}
                self.signature_status = "valid" if pub.lower() in keys else "untrusted"
        if not require or self.signature_status == "valid":
            return
        why = {"unsigned": "it is not signed (a model written before signing, or its signature was removed)",
               "invalid": "its signature does not match its content (the model was edited and its hash recomputed)",
               "untrusted": f"it is signed by key {self.signer}, which is not trusted here (pass that key's "
                            "public file with --trusted-key if you trust it)"}[self.signature_status]
        raise ValueError(f"refusing model '{path}': {why}; retrain it with `foodvision walnut train`, or pass "
                         "--allow-unsigned to use it anyway")

    def __repr__(self) -> str:
        gamma = self.svc.gamma if self.gamma is None else format(self.gamma, ".4g")
        return (f"WalnutModel(features={list(self.feature_names)}, C={self.svc.C:g}, "
                f"gamma={gamma}, sha256={self.sha256[:12]}...)")


def _fit_recipe(F: np.ndarray, y: np.ndarray, n_features: int, C_grid: tuple[float, ...], g_grid: tuple[float, ...],
                cv_folds: int, rng: np.random.Generator) -> dict[str, Any]:
    """Steps 1-4 of :func:`train_model` on ``(F, y)``: the selection, scaler and SVC."""
    from sklearn.preprocessing import StandardScaler
    from sklearn.svm import SVC

    Z = StandardScaler().fit_transform(F)
    C_all, _g_all, _ = cv_select(Z, y, C_grid, g_grid, cv_folds, rng)
    rfe = SVMRFE(C=C_all, gamma="scale", n_features_to_select=int(n_features)).fit(Z, y)
    # the kept features in column order (so that a model of all features takes them in
    # FEATURE_NAMES order); their RFE order, best first, goes into the metadata
    sel = np.flatnonzero(rfe.support_)
    C_k, g_k, cv_acc = cv_select(Z[:, sel], y, C_grid, g_grid, cv_folds, rng)
    scaler = StandardScaler().fit(F[:, sel])
    svc = SVC(C=C_k, gamma=g_k / sel.size, kernel="rbf").fit(scaler.transform(F[:, sel]), y)
    return {"selected": sel, "scaler": scaler, "svc": svc, "C_rfe": float(C_all), "cv_accuracy": float(cv_acc),
            "best_first": [int(i) for i in rfe.elimination_order_[::-1] if rfe.support_[i]]}


def train_model(data: Any, labels: Any = None, *, n_features: int = 6, seed: int = 0,
                C_grid: Sequence[float] | None = None, g_grid: Sequence[float] | None = None,
                cv_folds: int = 3, oof_folds: int = 5, feature_names: Sequence[str] | None = None,
                mm_per_px: float | None = None, n_jobs: int = 1, metadata: dict | None = None,
                oof: str = "nested") -> WalnutModel:
    """Train the shell/meat model: standardise, SVM-RFE, CV of C and gamma, final SVM.

    Steps (the same as one trial of the protocol, on all the data):

    1. standardise the 56 features;
    2. choose C (and gamma) by stratified ``cv_folds``-fold CV on all features;
    3. SVM-RFE (:class:`foodvision.selection.SVMRFE`, ``gamma="scale"``) ranks
       the features; keep the best ``n_features``;
    4. choose C and gamma again by CV on the kept features, fit the final SVC
       and a scaler on those features only;
    5. out-of-fold decision values (``oof_folds``-fold) for choosing operating
       points.  With ``oof="nested"`` (default) steps 1-4, the selection
       included, are repeated on each fold's training part, so the scores are
       those of the whole recipe on unseen samples (honest, ``oof_folds + 1``
       times the work); ``oof="fixed"`` keeps the final selection, C and gamma
       and refits only the scaler and SVC per fold (faster, slightly
       optimistic because the selection has seen the held-out fold).

    Parameters
    ----------
    data : WalnutDataset or array-like (n, 56)
        A dataset (its images are segmented and their features computed) or
        a feature matrix in :data:`foodvision.texture.FEATURE_NAMES` order.
    labels : array-like (n,), optional
        ``"shell"``/``"meat"`` or 1/0; required with a feature matrix.
    n_features : int
        Features to keep (6 in the text).
    seed : int
        Seeds the CV splits.
    C_grid, g_grid : sequences of float
        CV grids; gamma = g / n_used_features on standardised data.  Defaults
        in :data:`foodvision.walnut.protocol.DEFAULT_C_GRID`, ``DEFAULT_G_GRID``.
    cv_folds, oof_folds : int
    feature_names : sequence of str, optional
        Column names of a feature matrix (default all 56).
    mm_per_px : float, optional
        Resolution (default: the dataset's, else 0.2).
    n_jobs : int
        Feature extraction workers.
    metadata : dict, optional
        Extra provenance stored in the model.
    oof : {"nested", "fixed"}
        How the out-of-fold scores are made (step 5).

    Returns
    -------
    WalnutModel
    """
    import sklearn
    from sklearn.model_selection import StratifiedKFold
    from sklearn.preprocessing import StandardScaler
    from sklearn.svm import SVC

    meta = dict(metadata or {})
    if hasattr(data, "features") and hasattr(data, "labels"):  # a WalnutDataset
        F = data.features(n_jobs=n_jobs)
        y = label_to_int(data.labels, "dataset labels")
        names = list(FEATURE_NAMES)
        mm_per_px = data.mm_per_px if mm_per_px is None else mm_per_px
        meta.setdefault("dataset", str(getattr(data, "root", "")))
    else:
        if labels is None:
            raise ValueError("labels are required when data is a feature matrix")
        F = as_float_array(data, "data", ndim=2)
        y = label_to_int(labels)
        names = list(feature_names) if feature_names is not None else list(FEATURE_NAMES)
        if F.shape[1] != len(names):
            raise ValueError(f"data has {F.shape[1]} columns but feature_names has {len(names)}")
        if F.shape[0] != y.shape[0]:
            raise ValueError(f"data has {F.shape[0]} rows but labels has {y.shape[0]}")
    mm_per_px = 0.2 if mm_per_px is None else float(mm_per_px)
    if not (isinstance(n_features, (int, np.integer)) and 1 <= n_features <= F.shape[1]):
        raise ValueError(f"n_features must be an int in [1, {F.shape[1]}], got {n_features!r}")
    if oof not in ("nested", "fixed"):
        raise ValueError(f"oof must be 'nested' or 'fixed', got {oof!r}")
    counts = np.bincount(y, minlength=2)
    # nested: each fold's training part is CV-split again
    need = max(cv_folds, oof_folds) if oof == "fixed" else max(oof_folds, int(np.ceil(cv_folds * oof_folds
                                                                                     / (oof_folds - 1))))
    if counts.min() < need:
        raise ValueError(f"need at least {need} samples of each class (cv_folds={cv_folds}, oof_folds={oof_folds}, "
                         f"oof={oof!r}), got {int(counts[0])} meat and {int(counts[1])} shell")
    C_grid = tuple(C_grid or DEFAULT_C_GRID)
    g_grid = tuple(g_grid or DEFAULT_G_GRID)
    rng = np.random.default_rng(seed)
    with sklearn.config_context(assume_finite=True):   # F was checked finite above
        fit = _fit_recipe(F, y, int(n_features), C_grid, g_grid, cv_folds, rng)
        sel, scaler, svc = fit["selected"], fit["scaler"], fit["svc"]
        scores = np.empty(y.shape[0])
        skf = StratifiedKFold(n_splits=oof_folds, shuffle=True, random_state=int(rng.integers(2**31 - 1)))
        for tr, te in skf.split(F, y):
            if oof == "nested":
                f = _fit_recipe(F[tr], y[tr], int(n_features), C_grid, g_grid, cv_folds, rng)
            else:
                sc = StandardScaler().fit(F[tr][:, sel])
                f = {"selected": sel, "scaler": sc,
                     "svc": SVC(C=svc.C, gamma=svc.gamma, kernel="rbf").fit(sc.transform(F[tr][:, sel]), y[tr])}
            scores[te] = f["svc"].decision_function(f["scaler"].transform(F[te][:, f["selected"]]))
    meta.update({"n_samples": int(y.size), "n_shell": int(counts[1]), "n_meat": int(counts[0]),
                 "C": float(svc.C), "gamma": float(svc.gamma), "C_rfe": fit["C_rfe"],
                 "cv_accuracy": fit["cv_accuracy"], "oof": oof,
                 "oof_accuracy": float(np.mean((scores > 0) == (y == 1))), "seed": int(seed),
                 "rfe_order_best_first": [names[i] for i in fit["best_first"]]})
    return WalnutModel([names[i] for i in sel], scaler, svc, oof_scores=scores, oof_labels=y,
                       mm_per_px=mm_per_px, metadata=meta)
