"""The compare stage: real beside simulated. ``inputs`` reads what the run has, ``overlay``
projects the simulated boxes into the dashcam frames, ``simview`` renders the simulated dashcam
view, ``recording`` writes the Rerun recording and its blueprint, ``report`` the metrics report;
``stage`` is the pipeline stage."""
