"""Deployment on a robot's own computer: ONNX export of trained navigators
(:mod:`lwmnav.deploy.export`, needs torch) and the torch-free ONNX Runtime navigator that runs
the exported file (:mod:`lwmnav.deploy.runtime`: onnxruntime, numpy and pillow only).

Nothing is imported here, so that ``import lwmnav.deploy.runtime`` on a robot never pulls in
the export side.
"""
