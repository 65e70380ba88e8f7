"""Colours of the scene's paths and markers (0xRRGGBB), shared by the scene and the page's legend."""

COLORS = {
    "desired": 0xD62728,
    "end_effector": 0x1F3F99,
    "macro_tip": 0x8E2BB0,
    "reference": 0x5B7FA6,
}
REFERENCE_OPACITY = 0.28  # of the rigid reference's ghost
