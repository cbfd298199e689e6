"""Closed-loop simulation of the nonlinear plant over the network, figures and reports."""
