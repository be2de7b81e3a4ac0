"""hwcodesign: hardware/software co-design of embedded perception models.

Stages, each a subpackage, with imports pointing upstream only (``tests/test_structure.py``)::

    data -> ert / cnn (models) -> quantize -> emit / cost -> verify -> pipeline -> explore -> cli
"""

__version__ = "0.1.0"
