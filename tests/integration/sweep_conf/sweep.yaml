# The tiny app of the Ray launcher tests (tests/integration/sweep_app.py).
x: 0  # the swept value, echoed into the job's result.json
fail: false  # true: the job raises before writing anything
crash: false  # true: the job's process exits at once, as if it were killed
crash_first: false  # true: so does its first attempt, and the launcher's re-run completes
sleep_s: 0.0  # seconds each job sleeps, so that concurrent jobs overlap and spread over the nodes
