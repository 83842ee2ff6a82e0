"""Large areas: a catalogue of cloud tiles, processed in buffered chunks on Dask.

catalog.py reads the tiles' headers (bounds, point counts, CRS) and lists their problems;
plan.py lays the chunks on a grid and checks the buffer; source.py streams the points of a
chunk and its buffer from every tile that touches it; chunk.py is the task a Dask worker
runs for one chunk; run.py schedules the chunks and merges their outputs into one folder.
"""
