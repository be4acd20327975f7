"""Datasets: the Washington RGB-D Object Dataset layouts (and the synthetic generator)."""

# The paper's 10 categories (the Washington dataset's subset it uses): named once here, read by the
# dataset reader, the generator and the command line (importing this costs nothing).
CATEGORIES = ("apple", "bowl", "calculator", "cell_phone", "coffee_mug", "tomato",
              "food_bag", "food_box", "marker", "notebook")
