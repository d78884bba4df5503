"""What a scenario describes, for every layer that builds it in Drake.

The scenario's typed sections (``schema``), its directives' models in a plant
(``models``) and the Barrett's motors driving the hand's joints
(``barrett_motors``): the station builds the whole world from them, the motion
planner its robot-only plant and the rollouts their reduced scene, so they sit
below ``planning``, ``systems`` and ``station`` and import none of them.
"""
