# docker compose -f docker/compose.yaml up --build
# Make a token in the running container:
#   docker compose -f docker/compose.yaml exec ebm ebm token create --role admin
services:
  ebm:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    ports:
      - "8000:8000"
    environment:
      EBM_DATA_DIR: /data
      EBM_MAX_UPLOAD_BYTES: "67108864"
    volumes:
      - ebm-data:/data
    restart: unless-stopped
volumes:
  ebm-data:
