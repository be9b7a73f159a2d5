"""Geometry both methods share: normalisation, homographies, two-view geometry."""
