"""Digital twins: the X-ray + laser rig (issue 3), poultry fillets (issue 4), walnuts.

Nothing outside ``sim`` (cameras, pipelines) imports this package's truth: the
twin writes recordings and ``truth.json``; pipelines read recordings.
"""
