"""Lab Streaming Layer: marker inlets and outlets, the recorder, file replay and live tracking.

Only this package knows pylsl or an LSL XML description; everything it hands on is plain numpy.
"""
