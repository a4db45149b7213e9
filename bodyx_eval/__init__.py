"""bodyx evaluator: dataset -> attributes -> observing variance -> classifiers -> metrics -> report."""

__version__ = "0.1.0"
