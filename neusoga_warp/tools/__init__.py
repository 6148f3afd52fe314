"""The model as an artifact: tools on a saved symbolic model.

`summary` (``neusoga inspect``), `explain` (every term of the field at a
point), `edit` (transform or replace rings and sheets), `cad` (SVG, DXF,
B-spline export), `csg` (two models combined), `report` (the one-page
figure).  Each is imported on its own; none is needed by the pipeline.
"""
