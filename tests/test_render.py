"""Labelled boxes drawn on an image (the annotated scene picture)."""

import numpy as np

from dbn3d.render import draw_boxes


def test_boxes_are_outlined_in_their_label_s_colour_and_the_truth_in_white():
    image = np.zeros((60, 80, 3), np.uint8)
    out = draw_boxes(image, [(20, 40, 10, 30, "bowl 0.90", "bowl"), (20, 40, 50, 70, "bowl 0.80", "bowl"),
                             (45, 55, 5, 15, "unknown 0.30", None)], thin=[(2, 8, 60, 75)])
    assert out.shape == image.shape and out.dtype == np.uint8 and not image.any()  # the input is left as it was
    left, right = out[30, 9], out[30, 49]  # the left edges of the two boxes (1-based column 10 and 50)
    assert left.any() and (left == right).all()  # one label, one colour
    assert (out[50, 4] == (160, 160, 160)).all()  # no label: grey
    assert (out[5, 59] == 255).all() and (out[5, 65] == 0).all()  # the truth: a 1-pixel white outline, hollow
    assert not out[30, 20].any()  # inside a box: the image
