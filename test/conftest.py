"""Shared test configuration."""

import os

# Small per-step solves are much faster on one BLAS thread (PLATFORM.md); set it before
# numpy loads in any test module.
os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')

# Isolate DDS: one domain per test run, discovery on this machine only. Set before any
# test imports rclpy or starts a node process (children inherit the environment).
if os.environ.get('PANTO_TEST_DOMAIN_BASE'):
    os.environ['ROS_DOMAIN_ID'] = str(int(os.environ['PANTO_TEST_DOMAIN_BASE']) + 19)
os.environ.setdefault('ROS_DOMAIN_ID', str(1 + os.getpid() % 100))
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
