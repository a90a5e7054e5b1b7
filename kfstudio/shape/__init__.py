"""Shapes: edges -> types -> votes -> correspondence -> distance. Knows no file and no GUI."""

from .chamfer import ChamferMatcher
from .correspond import greedy_assignment, matching_distance, optimal_assignment
from .definition import ALL_PARTS, PAPER_PARTS
from .edges import edges_from_image, edges_from_mask, edges_from_polyline, region_box
from .histogram import TypeHistogram, order_type, type_histogram
from .match import Match, Matcher, NoMatch, OrderStructureMatcher, match
from .shape_context import ShapeContextMatcher
from .votes import normalise_votes, vote_matrix

__all__ = [
    "ALL_PARTS",
    "PAPER_PARTS",
    "ChamferMatcher",
    "Match",
    "Matcher",
    "NoMatch",
    "OrderStructureMatcher",
    "ShapeContextMatcher",
    "TypeHistogram",
    "edges_from_image",
    "edges_from_mask",
    "edges_from_polyline",
    "greedy_assignment",
    "match",
    "matching_distance",
    "normalise_votes",
    "optimal_assignment",
    "order_type",
    "region_box",
    "type_histogram",
    "vote_matrix",
]
