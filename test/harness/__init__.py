"""The test harness: launching nodes as ros2 run does (launch), an in-test probe node (probe), the
fault kit and its tally (faults), bag and recorder helpers (bags, recording), identification truths
(identification) and a standalone lockstep publisher process (lockstep_publisher)."""
