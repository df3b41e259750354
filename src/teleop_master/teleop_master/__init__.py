"""Master site: DOB acceleration control, RFOB, observer-predictor, bilateral law, local
rendering of the estimated environment.
"""
