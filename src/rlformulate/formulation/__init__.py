"""How a problem is formulated: candidate state spaces and their union (``spaces``), derived features
(``transforms``) and reward candidates as weighted sums of logged components (``rewards``)."""
