"""Digital twins: the X-ray + laser rig, the poultry fillets that cross it, and the walnut sorter line.

:mod:`~foodvision.sim.rig` describes the rig, :mod:`~foodvision.sim.twin`
renders it (:mod:`~foodvision.sim.scene` the calibration model,
:mod:`~foodvision.sim.poultry` the fillets with their contaminants);
:mod:`~foodvision.sim.walnut` images walnut fragments and
:mod:`~foodvision.sim.walnut_line` runs them on the sorter's belt.

Nothing outside ``sim`` (cameras, pipelines) imports this package's truth: the
twin writes recordings and ``truth.json``; pipelines read recordings.
"""
