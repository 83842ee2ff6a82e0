"""Accuracy of detected trees against reference trees (`forestfuel evaluate`, the demo, the
tests and bench/accuracy.py share it).

matching.py: one-to-one treetop matching; trees.py: tree sets read from GeoPackage, GeoJSON,
CSV or LAS/LAZ; scores.py: detection, height and crown-area scores and their files. It sits
above io and below synthetic: it never imports a stage.
"""
