"""DatasetForce (the authors' data layout, DESIGN.md §6): reader, writer and pseudo-label files.

One import point for the pieces, each in its own module:
    * :func:`write_dataset` (:mod:`forceopt.data.datasetforce_write`): Recordings -> files;
    * :class:`DatasetForce` (:mod:`forceopt.data.datasetforce_read`): files -> Recordings / Sequences;
    * the clip-cutting rule and the initial state: :mod:`forceopt.data.clips`;
    * :func:`write_pseudo_labels`, :func:`read_pseudo_labels` (:mod:`forceopt.data.pseudo_labels`);
    * the layout, time strings and pose conventions: :mod:`forceopt.data.datasetforce_layout`.
"""

from forceopt.data.clips import ClipWindow
from forceopt.data.dataset_config import DatasetConfig
from forceopt.data.datasetforce_layout import image_path, timestamps_at_fps
from forceopt.data.datasetforce_read import DatasetForce, open_dataset_cached
from forceopt.data.datasetforce_write import write_dataset, write_object
from forceopt.data.pseudo_labels import read_pseudo_labels, write_pseudo_labels

__all__ = ["ClipWindow", "DatasetConfig", "DatasetForce", "image_path", "open_dataset_cached", "read_pseudo_labels",
           "timestamps_at_fps", "write_dataset", "write_object", "write_pseudo_labels"]
