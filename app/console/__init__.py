"""The experiment console in the browser (viser): panels, controls, roles and the access gate."""
