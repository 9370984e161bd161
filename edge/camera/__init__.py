"""Cameras that yield frame bundles: the interface and fault codes are in base.py.

``edge.camera.factory.open_camera(kind, **options)`` opens one (``kinect``,
``replay``, ``synthetic``); ``averaging.average_depth`` is the pure N-frame
depth averaging. Importing this package never imports the Kinect SDK.
"""
