"""The one exception type of the network package."""


class NetworkError(ValueError):
    """A feeder, placement, parameter or power flow that cannot be used; the message names the thing and the value."""
