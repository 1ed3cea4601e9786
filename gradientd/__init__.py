"""gradientd: sensorless longitudinal road-gradient estimation from CAN bus data.

Implements Mangan & Wang, IEEE/ASME Trans. Mechatronics 12(3), 2007.
"""

__version__ = "0.1.0"
