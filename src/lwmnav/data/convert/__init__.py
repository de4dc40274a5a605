"""Raw robot recordings → datasets in the GNM layout (`lwmnav data convert …`).

``recon``: RECON hdf5 files. ``rosbag``: ROS 1 ``.bag`` files and ROS 2 bag folders, read
with the pure-Python ``rosbags`` library. Both are resumable, parallel over files, skip and
count corrupt frames, and write ``lwmnav_dataset.yaml`` so that ``lwmnav data check`` and
``NavDataset`` read the output directly.
"""
