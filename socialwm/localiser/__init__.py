"""Goal-image localisation on the scene's map (ours, not the paper's): the `social_wm_plus` row's image goals.

A small CNN reads the depth of each image column from an RGB view (`model.DepthFromRGB`, stage 04 trains
it on the collected frames against the depth camera's row); `matcher` places a goal image's predicted
depth row on the walls-only map, node by node along the topological memory from the robot's start.
docs/method.md, "Image goals by localisation".
"""
