# coordinator service
