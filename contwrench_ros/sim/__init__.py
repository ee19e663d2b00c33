"""Floor 3, simulation: scenarios, the palpation phantom, lab-like recordings.

Makes the data the estimator is judged on; imports only floors 0-2.
"""
