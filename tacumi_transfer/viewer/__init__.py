"""3-D replay viewer (meshcat), served on the loopback interface only."""

from .meshcat_view import ReplayViewer, ViewerData, export_html, load_viewer_data, serve

__all__ = ["ReplayViewer", "ViewerData", "export_html", "load_viewer_data", "serve"]
