"""meshcat, imported once, here: its import raises a DeprecationWarning (its server module
imports pyzmq's deprecated ``zmq.eventloop.ioloop``), silenced. The viewer's modules take meshcat
from this module, so that whichever is imported first does not warn."""

import warnings

with warnings.catch_warnings():
    warnings.simplefilter("ignore", DeprecationWarning)
    import meshcat
    import meshcat.geometry as mg
    import umsgpack
    from meshcat.animation import Animation, AnimationClip, AnimationTrack
    from meshcat.commands import SetAnimation
    from meshcat.servers import zmqserver

__all__ = ["Animation", "AnimationClip", "AnimationTrack", "SetAnimation", "meshcat", "mg", "umsgpack", "zmqserver"]
