"""The paper's annotation tools (supplementary): per-frame 6D poses from 2D keypoints (PnP) and contact
points on the mesh from 2D fingertip annotations."""
