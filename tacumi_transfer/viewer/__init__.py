"""3-D replay viewer (meshcat)."""

from .meshcat_view import ReplayViewer, ViewerData, load_viewer_data

__all__ = ["ReplayViewer", "ViewerData", "load_viewer_data"]
