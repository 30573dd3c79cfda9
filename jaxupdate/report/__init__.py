"""What the user reads: the story of an update, the HTML report and the figures (2-D, 3-D, FRF).

Figures draw result objects; matplotlib is imported on the first drawing.
"""
