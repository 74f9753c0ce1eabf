"""HumanEva-I as distributed, read into eetrack's units.

The modules restate ``docs/humaneva-format.md`` (itself a restatement of HumanEva's support
code v1.1); section numbers (§) refer to it. Everything returned is in metres (the dataset's Vicon
world is millimetres, Z up; eetrack's is metres, Z up, so only the unit changes).

- :mod:`~eetrack.datasets.humaneva.layout`: subjects, actions, trials and cameras, the tree of files
  of a trial, the partitions' synced-frame ranges, the ``.cal`` cameras and ``HumanEvaError``.
- :mod:`~eetrack.datasets.humaneva.sync`: the ``.ofs`` files and the official multi-camera
  synchronisation that numbers the synced frames.
- :mod:`~eetrack.datasets.humaneva.video`: the AVI frames.
- :mod:`~eetrack.datasets.humaneva.mocap`: the mocap ``.mat`` reader (markers and point labels).
- :mod:`~eetrack.datasets.humaneva.measurements`: the actor's ``.mp`` file, the torso radius and the
  cone radii of eetrack's body parts.
- :mod:`~eetrack.datasets.humaneva.pose`: the official 20 end points from the markers.
- :mod:`~eetrack.datasets.humaneva.joints`: the end points as eetrack's 15 joints, and the official
  error.
- :mod:`~eetrack.datasets.humaneva.trial`: ``HumanEvaTrial``, one opened trial.
- :mod:`~eetrack.datasets.humaneva.convert`: a trial written as an eetrack sequence folder.
"""
