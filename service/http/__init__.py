"""The HTTP edge: `service.http.app.create_app` builds the FastAPI app.

Never imports `service.cli`.
"""
