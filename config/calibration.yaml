# Calibration sheet of the embedded demo (written by scripts/make_demo_data.py).
colour_checker: ../resources/demo/calibration/colour_checker.dng
flat_field: ../resources/demo/calibration/flat_field.dng
reflector: ../resources/demo/calibration/reflector.dng
square_mm: 3.0
# centres of the top-left, top-right, bottom-right and bottom-left patches, developed pixels
checker_corners_px: [[42.0, 45.0], [238.0, 45.0], [238.0, 255.0], [42.0, 255.0]]
