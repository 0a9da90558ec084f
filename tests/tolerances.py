"""The one tolerance table of the test suite.

Every numerical tolerance a test uses lives here, with its reason, so that a
reviewer sees in one place how strict the suite is.  Add entries under your
subsystem's heading; never inline a magic tolerance in a test.
"""

TOL: dict[str, float] = {
    # --- camera (Tsai, line-scan, LUTs) ---------------------------------------------
    # --- rig twin and calibration from images --------------------------------------
    # --- X-ray inspection ------------------------------------------------------------
    # --- texture features ------------------------------------------------------------
    # --- selection (SVM-RFE) ---------------------------------------------------------
    # --- walnut protocol ---------------------------------------------------------------
    # --- sorter ------------------------------------------------------------------------
}
