"""Datasets: the Washington RGB-D Object Dataset layouts (and the synthetic generator)."""

# The paper's 10 categories (the Washington dataset's subset it uses): named once here, read by the
# dataset reader, the generator and the command line (importing this costs nothing).
CATEGORIES = ("apple", "bowl", "calculator", "cell_phone", "coffee_mug", "tomato",
              "food_bag", "food_box", "marker", "notebook")
# The other categories of the RGB-D Scenes tables (Lai et al. 2011: caps, cereal boxes, soda cans and
# flashlights stand among the bowls and mugs): the generator draws them too, so that a model of generated
# views can know every object of a real table. Appended after the 10, so that the 10's seeds stay.
SCENE_CATEGORIES = ("cap", "cereal_box", "soda_can", "flashlight")
# Further Washington categories whose shapes tell them from the 14 (cans of food, keyboards, binders,
# batteries, glue sticks, light bulbs, bananas: what else lies on an office or kitchen table); drawn
# by the generator after them, sizes from the products' published dimensions.
HOUSEHOLD_CATEGORIES = ("food_can", "keyboard", "binder", "dry_battery", "glue_stick", "lightbulb", "banana")
# The Washington dataset's fruit and vegetables besides the apple, the tomato and the banana: alike in
# shape, told apart by size, outline and colour; drawn by the generator after the household families.
PRODUCE_CATEGORIES = ("orange", "lemon", "lime", "peach", "pear", "onion", "potato", "bell_pepper", "garlic")
