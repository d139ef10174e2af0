"""On-line estimation of what the model assumes and the world may not hold."""
