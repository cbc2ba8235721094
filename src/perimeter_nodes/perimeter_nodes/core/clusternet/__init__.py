"""Learned wall clustering (DeepPerimeter's ClusterNet). Importing this package registers the
'clusternet' clusterer in the perimeter stage's registry (core.perimeter.clustering)."""
from ..perimeter.clustering import register_clusterer
from .clusterer import ClusterNetClusterer

register_clusterer('clusternet', ClusterNetClusterer)

__all__ = ['ClusterNetClusterer']
