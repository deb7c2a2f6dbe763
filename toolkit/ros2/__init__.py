"""Real-robot recordings: ROS 2 bags imported into the trial format (`nametk logs import-ros2`).

A stage of its own above `recording` (whose `TrialWriter` it writes with) and
`trials` (whose run folder and index it fills), read without a ROS install
through `rosbags`.

- mapping.py: the mapping file (topics, camera, trial split), validated.
- bag.py: `open_bag` -> `Bag`: topics, deserialised messages, the bag's sha256.
- images.py: Image / CompressedImage / CameraInfo -> RGB, metric depth, `CameraModel`.
- transforms.py: `TransformBuffer`, a small tf for the camera's pose and depth's mount.
- pairing.py: RGB-D pairs by nearest capture time, `PairingReport`.
- registration.py: `register_depth`, depth moved into the colour camera.
- split.py: instructions (topic or sidecar) and the trials' time spans.
- plan.py: `plan_bag`, everything checked before anything is written.
- trial_stream.py: `TrialStream`, one trial written while the images stream past.
- importer.py: `import_bags`, the run folder, all or nothing.
- sim_bag.py: `write_sim_bag`, RealSense-like bags from rendered sim scenes (tests, benchmark).
"""
