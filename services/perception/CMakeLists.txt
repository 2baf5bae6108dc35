# perception service
