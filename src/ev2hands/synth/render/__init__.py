"""Render stage: camera, CPU rasterizer, shading, scene (hands, forearms, backgrounds), colour, sub-frames."""
