# controller service
