"""Test session setup: DDS isolated per run (localhost only, a random domain), ament index found."""
import os
import random
import sys
from pathlib import Path

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ['ROS_DOMAIN_ID'] = os.environ.get('PERIMETER_TEST_DOMAIN_ID', str(random.randint(1, 100)))
os.environ.setdefault('AMENT_PREFIX_PATH', sys.prefix)

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = Path(os.environ.get('PERIMETER_SHARED_DATA', REPO.parent / 'shared' / 'data'))
