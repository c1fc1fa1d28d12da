"""The static world: polylines, the road network (lanes, connectors, junctions, parking strips,
crosswalks), signal plans and heads, and the nuPlan map layers written as GPKG."""
