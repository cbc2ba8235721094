"""`perimeter eval PRED.json GT.json`: accuracy of a predicted perimeter against ground truth."""
from __future__ import annotations

import argparse
import json

from ..core.evaluation.metrics import evaluate_polygon
from ..core.io.report import read_polygon_json

_LABELS = {
    'iou': ('2D IoU', ''), 'corner_error_m': ('corner error', 'm'), 'spurious_corners': ('spurious corners', ''),
    'precision_03': ('corner precision @0.3 m', ''), 'recall_03': ('corner recall @0.3 m', ''),
    'f1_03': ('corner F1 @0.3 m', ''), 'precision_05': ('corner precision @0.5 m', ''),
    'recall_05': ('corner recall @0.5 m', ''), 'f1_05': ('corner F1 @0.5 m', ''),
    'angle_error_deg': ('wall angle error', 'deg'),
}


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser('eval', help='compare a perimeter.json with a ground-truth polygon',
                                   description=__doc__)
    parser.add_argument('pred', metavar='PRED.json', help='predicted perimeter.json (or any {"polygon": ...})')
    parser.add_argument('gt', metavar='GT.json', help='ground truth {"frame_id": "map", "polygon": ..., "height": h}')
    parser.add_argument('--json', action='store_true', help='print one JSON object instead of a table')
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    metrics = evaluate_polygon(read_polygon_json(args.pred), read_polygon_json(args.gt)).as_dict()
    if args.json:
        print(json.dumps(metrics))
        return 0
    for key, value in metrics.items():
        label, unit = _LABELS[key]
        print(f'{label:<26} {value:8.3f} {unit}'.rstrip())
    return 0
