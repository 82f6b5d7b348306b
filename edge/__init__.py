"""Step2Motion Edge runtime: insoles -> orientation -> windows -> model -> pose -> sinks.

Data flows one way; each stage is one module with a typed interface (see README "Architecture").
"""

__version__ = "0.1.0"
