"""The live light-field viewer: a stream rendered on the fly and shown in a browser
(or on a Looking Glass) with parallax, playback, camera and transfer-function edits.

    handle = lfdvr.view(source, camera, tf)   # serves in a background thread
    handle.url                                # open it; handle.close() when done

Imported lazily: the server needs aiohttp (``pip install lfdvr[viewer]``), the
command-line parser does not.
"""

__all__ = ["Steps", "ViewerHandle", "ViewerServer", "view"]


def __getattr__(name):
    if name in ("view", "ViewerHandle"):
        from . import api

        return getattr(api, name)
    if name == "ViewerServer":
        from .server import ViewerServer

        return ViewerServer
    if name == "Steps":
        from .timeline import Steps

        return Steps
    raise AttributeError(f"module 'lfdvr.viewer' has no attribute {name!r}")
