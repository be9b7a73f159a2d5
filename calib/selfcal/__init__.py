"""Paper 000 (Wu, Li, Hu): the five intrinsics from groups of orthogonal stage translations.

``linear`` (the paper's solve), ``observability`` (Proposition 2), ``refine`` (bundle
adjustment that knows the stage moves), ``tracking`` (image features), ``screening`` (frame
quality), ``pipeline`` (tracked groups -> both estimates), ``sequence`` (frames -> calibration).
"""
