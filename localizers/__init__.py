"""Interchangeable localizers behind one protocol (see :mod:`localizers.base`).

``localizers.create(name, **config)`` makes one by name, ``localizers.available()`` lists the
names whose optional dependencies are installed::

    import localizers
    loc = localizers.create("kiss-icp", voxel_size=0.05)
    loc.reset(sequence.camera, sequence.mount)   # mount may be None
    for frame in sequence:
        est = loc.update(frame)                   # est.T_world_cam, est.planar, est.status

=================  ==========================================================  ==================
name               what                                                        needs
=================  ==========================================================  ==================
``oracle``         ground truth in the localizer's world frame                 --
``dead-reckoning`` noisy wheel odometry (recorded or simulated), a floor        --
``open3d-rgbd``    Open3D RGB-D odometry (tensor/legacy; hybrid + keyframes)    open3d
``open3d-model``   depth frame-to-model ICP against a TSDF model (KinectFusion)   open3d
``kiss-icp``       KISS-ICP point-to-map ICP on the depth cloud                 kiss-icp
``pose-graph``     keyframe pose graph over a front-end, loop closures, iSAM2   gtsam, open3d
``drifted``        the oracle plus a seeded random-walk drift per metre         --
``implicit``       learned: solver head (default) or backbone regression        opencv, safetensors
                                                                               (regression: + torch)
=================  ==========================================================  ==================

World frame: the start chassis frame with a mount (first pose ``mount.T_base_cam``), the first
camera frame without one (first pose identity). Importing this package imports numpy only;
open3d, kiss_icp and gtsam load when a localizer that wraps them is created. The module functions
(``create``, ``config_class``, ``available``, ``registered``, ``register``, ``weights_digest``) are
the methods of ``localizers.REGISTRY``, a :class:`logogeo.registry.Registry`; ``docs/extending.md``
says how to add a localizer.
"""

from localizers.base import (
    REGISTRY,
    ConfigError,
    Estimate,
    Localizer,
    LocalizerConfig,
    Status,
    TrackingLocalizer,
    available,
    config_class,
    create,
    feed,
    register,
    registered,
    weights_digest,
)

__all__ = [
    "REGISTRY",
    "ConfigError",
    "Estimate",
    "Localizer",
    "LocalizerConfig",
    "Status",
    "TrackingLocalizer",
    "available",
    "config_class",
    "create",
    "feed",
    "register",
    "registered",
    "weights_digest",
]
