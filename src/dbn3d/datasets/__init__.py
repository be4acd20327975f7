"""Datasets: the Washington RGB-D Object Dataset layouts (and the synthetic generator)."""

# The paper's 10 categories (the Washington dataset's subset it uses): named once here, read by the
# dataset reader, the generator and the command line (importing this costs nothing).
CATEGORIES = ("apple", "bowl", "calculator", "cell_phone", "coffee_mug", "tomato",
              "food_bag", "food_box", "marker", "notebook")
# The other categories of the RGB-D Scenes tables (Lai et al. 2011: caps, cereal boxes, soda cans and
# flashlights stand among the bowls and mugs): the generator draws them too, so that a model of generated
# views can know every object of a real table. Appended after the 10, so that the 10's seeds stay.
SCENE_CATEGORIES = ("cap", "cereal_box", "soda_can", "flashlight")
