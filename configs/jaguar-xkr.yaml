# gradientd config for the paper's test car, a Jaguar XKR (Mangan & Wang 2007),
# on the example powertrain database dbc/gradientd.dbc.
#
# Sections: vehicle, estimator (gradientd.params), can, signals (gradientd.can.mapping),
# daemon, metrics (gradientd.settings). Units are in the key names.

vehicle:
  # (filled by the estimator work, issue #2)

estimator:

can:

signals:

daemon:

metrics:
