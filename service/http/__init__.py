"""The HTTP edge: `cablespan.service.http.app.create_app` builds the FastAPI app.

Never imports `cablespan.service.cli`.
"""
