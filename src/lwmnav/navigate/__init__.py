"""Navigators, the one home of them (``docs/design.md``, "Navigators").

* :mod:`~lwmnav.navigate.api`: the torch-free :class:`Navigator`, its :class:`Answer` (with
  STOP), the wrapper base and the no-vision ablation;
* :mod:`lwmnav.arrival` (beside it, for the training side too): arrival rules;
* :mod:`~lwmnav.navigate.reflex`, :mod:`~lwmnav.navigate.goal_memory`,
  :mod:`~lwmnav.navigate.search`: behaviours that wrap any navigator;
* :mod:`~lwmnav.navigate.learned`: planner and policy navigators (torch);
* :mod:`~lwmnav.navigate.onnx`: an exported file run by onnxruntime (torch-free);
* :mod:`~lwmnav.navigate.privileged`: the oracle and the blind floors;
* :mod:`~lwmnav.navigate.specs`: navigators from their command-line specs.

Nothing is imported here, so that a robot importing the torch-free modules never pulls in torch.
"""
