"""The NAVSIM / OpenScene / nuPlan format layer.

scene.py, map_api.py: the in-memory contracts (Scene/Frame, MapAPI/MapLayer).
logs.py: log pickles -> scenes; splits.py: split manifests -> scenes; safe_pickle.py: the
restricted unpickler; sensors.py: .pcd and JPEG blobs; gpkg.py (+ gpkg_geometry.py, utm.py):
nuPlan GeoPackage maps; maps.py: GPKG -> parquet -> MapAPI; route.py: route and lane graph.
"""
