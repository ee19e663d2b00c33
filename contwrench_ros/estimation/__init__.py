"""Floor 2, estimation: the wrench estimate (15)-(17), the performance index (23), priors, covariance.

Written once against the model protocols of :mod:`contwrench_ros.models`; imports only floors 0-1.
"""
