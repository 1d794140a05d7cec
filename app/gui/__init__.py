"""The technician GUI (PySide6 + pyqtgraph): devices, live plots, procedure, results, sessions."""
